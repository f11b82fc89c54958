"""Experimenter console routes (HTML): login, studies, participants, sessions, run sheet.

Every page needs a login (else 303 to ``/login``); every POST carries ``csrf_token`` (else
403). A route parses the form, calls one backend service inside ``db.write()`` and redirects
(303) to the page showing the result; a form that does not parse is shown again with its
errors (422).
"""

from __future__ import annotations

import datetime as dt
from typing import Annotated

from fastapi import APIRouter, HTTPException, Query, Request
from fastapi.responses import HTMLResponse, RedirectResponse, Response

from studyapp.core.security import csrf_token, login_session, logout_session
from studyapp.errors import Conflict, FormError, Invalid, LoginLocked, NotFound, Unauthorized
from studyapp.models import (
    ParticipantCreate,
    SessionCreate,
    SessionStatus,
    SessionUpdate,
    TrialOutcome,
    TrialStatus,
    TrialUpdate,
    WithdrawMode,
    paper_protocol,
)
from studyapp.services import experimenters as experimenters_svc
from studyapp.services import participants as participants_svc
from studyapp.services import sessions as sessions_svc
from studyapp.services import studies as studies_svc
from studyapp.web import views
from studyapp.web.deps import (
    CheckedForm,
    CurrentUser,
    CurrentWriter,
    DatabaseDep,
    actor,
    safe_next,
)
from studyapp.web.forms import (
    parse_date,
    parse_groups,
    parse_study_create,
    parse_study_update,
    study_values,
    text,
    values_from_protocol,
)
from studyapp.web.pages import (
    DashboardPage,
    LoginPage,
    ParticipantPage,
    RunSheetPage,
    SessionNewPage,
    StudyFormPage,
    StudyPage,
)
from studyapp.web.render import render, templates

router = APIRouter()

#: what the run sheet's end-session form offers (the backend's state machine allows these)
SESSION_MOVES: dict[str, list[str]] = {
    "scheduled": ["no_show", "aborted"],
    "running": ["completed", "aborted"],
}


def _see_other(url: str) -> RedirectResponse:
    return RedirectResponse(url, status_code=303)


def _not_found(exc: NotFound) -> HTTPException:
    return HTTPException(status_code=404, detail=exc.message)


def _form_errors(exc: FormError | Invalid | Conflict, *, conflict_field: str) -> dict[str, str]:
    """Field -> message for re-showing a form (a conflict goes under ``conflict_field``)."""
    if isinstance(exc, FormError):
        return exc.errors
    if isinstance(exc, Invalid):
        return {exc.field: exc.reason}
    return {conflict_field: exc.message}


# --------------------------------------------------------------------------- login
@router.get("/", include_in_schema=False)
def root() -> RedirectResponse:
    return _see_other("/console")


@router.get("/login", response_class=HTMLResponse)
def login_page(request: Request, next: str = "/console") -> HTMLResponse:
    return render(request, LoginPage(csrf_token=csrf_token(request), next_url=safe_next(next)))


@router.post("/login", response_class=HTMLResponse)
def login(request: Request, db: DatabaseDep, form: CheckedForm) -> Response:
    settings = request.app.state.settings
    username = text(form, "username")
    password = form.get("password")
    next_url = safe_next(text(form, "next"))
    client_ip = request.client.host if request.client else "unknown"
    try:
        with db.write() as s:
            user = experimenters_svc.authenticate(
                db=s,
                settings=settings,
                username=username,
                password=password if isinstance(password, str) else "",
                client_ip=client_ip,
            )
    except (Unauthorized, LoginLocked) as exc:
        page = LoginPage(
            csrf_token=csrf_token(request), next_url=next_url, username=username,
            error=exc.message,
        )
        resp = render(request, page, status_code=exc.status_code)
        if isinstance(exc, LoginLocked):
            resp.headers["Retry-After"] = str(int(exc.retry_after_s) + 1)
        return resp
    login_session(request, user.id or 0)
    return _see_other(next_url)


@router.post("/logout")
def logout(request: Request, user: CurrentUser, form: CheckedForm) -> RedirectResponse:
    logout_session(request)
    return _see_other("/login")


# --------------------------------------------------------------------------- dashboard
@router.get("/console", response_class=HTMLResponse)
def dashboard(request: Request, user: CurrentUser, db: DatabaseDep) -> HTMLResponse:
    with db.read() as s:
        studies = views.study_rows(db=s)
    return render(
        request, DashboardPage(user=user.username, csrf_token=csrf_token(request),
                               studies=studies)
    )


# --------------------------------------------------------------------------- studies
@router.get("/console/studies/new", response_class=HTMLResponse)
def study_new(request: Request, user: CurrentUser) -> HTMLResponse:
    page = StudyFormPage(
        user=user.username, csrf_token=csrf_token(request), study_id=None,
        action_url="/console/studies",
        values=values_from_protocol("Field study (paper)", "", paper_protocol()),
    )
    return render(request, page)


@router.post("/console/studies", response_class=HTMLResponse)
def study_create(request: Request, user: CurrentWriter, db: DatabaseDep,
                 form: CheckedForm) -> Response:
    try:
        data = parse_study_create(form)
        with db.write() as s:
            study = studies_svc.create_study(db=s, data=data, actor=actor(user))
    except (FormError, Invalid) as exc:
        errors = _form_errors(exc, conflict_field="form")
        page = StudyFormPage(
            user=user.username, csrf_token=csrf_token(request), study_id=None,
            action_url="/console/studies", values=study_values(form), errors=errors,
        )
        return render(request, page, status_code=422)
    return _see_other(f"/console/studies/{study.id}")


def _study_page(request: Request, user: str, db: DatabaseDep, study_id: int, *,
                errors: dict[str, str] | None = None, flash: str | None = None) -> StudyPage:
    with db.read() as s:
        try:
            study = studies_svc.get_study(db=s, study_id=study_id)
        except NotFound as exc:
            raise _not_found(exc) from exc
        sessions = views.session_rows(db=s, study=study)
        return StudyPage(
            user=user,
            csrf_token=csrf_token(request),
            flash=flash,
            study_id=study.id or 0,
            name=study.name,
            version=study.version,
            protocol_summary=views.protocol_summary(study),
            consent_version=request.app.state.settings.consent_version,
            participants=views.participant_rows(db=s, study_id=study.id or 0),
            sessions=sessions,
            balance=views.balance_view(db=s, study_id=study.id or 0),
            status=views.study_status(sessions),
            exports=views.export_links(study),
            errors=errors or {},
        )


@router.get("/console/studies/{study_id}", response_class=HTMLResponse)
def study_detail(request: Request, study_id: int, user: CurrentUser,
                 db: DatabaseDep) -> HTMLResponse:
    return render(request, _study_page(request, user.username, db, study_id))


@router.get("/console/studies/{study_id}/edit", response_class=HTMLResponse)
def study_edit_page(request: Request, study_id: int, user: CurrentUser,
                    db: DatabaseDep) -> HTMLResponse:
    with db.read() as s:
        try:
            study = studies_svc.get_study(db=s, study_id=study_id)
        except NotFound as exc:
            raise _not_found(exc) from exc
    page = StudyFormPage(
        user=user.username, csrf_token=csrf_token(request), study_id=study_id,
        action_url=f"/console/studies/{study_id}/edit",
        values=values_from_protocol(study.name, study.description, study.get_protocol()),
    )
    return render(request, page)


@router.post("/console/studies/{study_id}/edit", response_class=HTMLResponse)
def study_edit(request: Request, study_id: int, user: CurrentWriter, db: DatabaseDep,
               form: CheckedForm) -> Response:
    try:
        with db.write() as s:
            current = studies_svc.get_study(db=s, study_id=study_id)
            data = parse_study_update(form, current=current.get_protocol())
            study = studies_svc.edit_study(db=s, study_id=study_id, data=data,
                                           actor=actor(user))
    except NotFound as exc:
        raise _not_found(exc) from exc
    except (FormError, Invalid, Conflict) as exc:
        errors = _form_errors(exc, conflict_field="form")
        page = StudyFormPage(
            user=user.username, csrf_token=csrf_token(request), study_id=study_id,
            action_url=f"/console/studies/{study_id}/edit", values=study_values(form),
            errors=errors,
        )
        return render(request, page, status_code=422 if not isinstance(exc, Conflict) else 409)
    return _see_other(f"/console/studies/{study.id}")


# --------------------------------------------------------------------------- participants
def _participant_page(request: Request, user: str, db: DatabaseDep, participant_id: int, *,
                      token: str | None = None, errors: dict[str, str] | None = None,
                      flash: str | None = None) -> ParticipantPage:
    with db.read() as s:
        try:
            p = participants_svc.get_participant(db=s, participant_id=participant_id)
        except NotFound as exc:
            raise _not_found(exc) from exc
        n_ratings = sum(
            1 for r in views.ratings_svc.list_ratings(db=s) if r.participant_code == p.code
        )
    url = str(request.base_url).rstrip("/") + f"/r/{token}" if token else None
    return ParticipantPage(
        user=user,
        csrf_token=csrf_token(request),
        flash=flash,
        study_id=p.study_id,
        participant_id=p.id or 0,
        code=p.code,
        consent_version=p.consent_version,
        consented_at=p.consented_at.strftime("%Y-%m-%d %H:%M UTC"),
        withdrawn=p.withdrawn_at is not None,
        data_deleted=p.data_deleted,
        ratings_in=n_ratings,
        rating_url=url,
        qr_svg=views.qr_svg(url) if url else None,
        errors=errors or {},
    )


@router.post("/console/studies/{study_id}/participants", response_class=HTMLResponse)
def participant_register(request: Request, study_id: int, user: CurrentWriter,
                         db: DatabaseDep, form: CheckedForm) -> Response:
    """Register with consent; the answer (200, not a redirect) shows the rating link and its
    QR code once: the token is not stored, so it never goes into a URL or a log."""
    consent_version = text(form, "consent_version")
    errors: dict[str, str] = {}
    if text(form, "consent_given") != "yes":
        errors["consent_given"] = "the participant must consent to take part"
    if not consent_version:
        errors["consent_version"] = "which consent text did the participant read?"
    if not errors:
        try:
            with db.write() as s:
                p, token = participants_svc.register_participant(
                    db=s,
                    data=ParticipantCreate(study_id=study_id, consent_version=consent_version,
                                           consent_given=True),
                    actor=actor(user),
                )
        except NotFound as exc:
            raise _not_found(exc) from exc
        except Invalid as exc:
            errors[exc.field] = exc.reason
    if errors:
        return render(request, _study_page(request, user.username, db, study_id, errors=errors),
                      status_code=422)
    page = _participant_page(request, user.username, db, p.id or 0, token=token,
                             flash=f"Registered {p.code}.")
    return render(request, page)


@router.get("/console/participants/{participant_id}", response_class=HTMLResponse)
def participant_detail(request: Request, participant_id: int, user: CurrentUser,
                       db: DatabaseDep) -> HTMLResponse:
    return render(request, _participant_page(request, user.username, db, participant_id))


@router.post("/console/participants/{participant_id}/link", response_class=HTMLResponse)
def participant_new_link(request: Request, participant_id: int, user: CurrentWriter,
                         db: DatabaseDep, form: CheckedForm) -> Response:
    """Issue a new rating token (the old link stops working), audited."""
    try:
        with db.write() as s:
            _p, token = participants_svc.reissue_token(
                db=s, participant_id=participant_id, actor=actor(user)
            )
    except NotFound as exc:
        raise _not_found(exc) from exc
    except Conflict as exc:
        raise HTTPException(status_code=409, detail=exc.message) from exc
    page = _participant_page(request, user.username, db, participant_id, token=token,
                             flash="New rating link issued; the old one no longer works.")
    return render(request, page)


@router.post("/console/participants/{participant_id}/withdraw", response_class=HTMLResponse)
def participant_withdraw(request: Request, participant_id: int, user: CurrentWriter,
                         db: DatabaseDep, form: CheckedForm) -> Response:
    reason = text(form, "reason")
    mode_raw = text(form, "mode")
    errors: dict[str, str] = {}
    if not reason:
        errors["reason"] = "a reason is required (it is audited)"
    try:
        mode = WithdrawMode(mode_raw)
    except ValueError:
        errors["mode"] = "choose keep or delete"
    if not errors:
        try:
            with db.write() as s:
                participants_svc.withdraw_participant(
                    db=s, participant_id=participant_id, mode=mode, actor=actor(user),
                    reason=reason,
                )
        except NotFound as exc:
            raise _not_found(exc) from exc
        except Conflict as exc:
            errors["mode"] = exc.message
    if errors:
        page = _participant_page(request, user.username, db, participant_id, errors=errors)
        return render(request, page, status_code=422)
    return _see_other(f"/console/participants/{participant_id}")


# --------------------------------------------------------------------------- sessions
def _session_new_page(request: Request, user: str, db: DatabaseDep, study_id: int, *,
                      errors: dict[str, str] | None = None,
                      assignment: dict[int, int] | None = None) -> SessionNewPage:
    with db.read() as s:
        try:
            study = studies_svc.get_study(db=s, study_id=study_id)
        except NotFound as exc:
            raise _not_found(exc) from exc
        proto = study.get_protocol()
        people = [
            (p.id or 0, p.code)
            for p in participants_svc.list_participants(db=s, study_id=study_id)
            if p.withdrawn_at is None and sessions_svc.participant_session(
                db=s, participant_id=p.id or 0) is None
        ]
    return SessionNewPage(
        user=user, csrf_token=csrf_token(request), study_id=study_id, study_name=study.name,
        n_groups=proto.n_groups, group_size=proto.group_size, participants=people,
        session_date=dt.date.today().isoformat(), errors=errors or {},
        assignment=assignment or {},
    )


@router.get("/console/studies/{study_id}/sessions/new", response_class=HTMLResponse)
def session_new(request: Request, study_id: int, user: CurrentUser,
                db: DatabaseDep) -> HTMLResponse:
    return render(request, _session_new_page(request, user.username, db, study_id))


@router.post("/console/studies/{study_id}/sessions", response_class=HTMLResponse)
def session_start(request: Request, study_id: int, user: CurrentWriter, db: DatabaseDep,
                  form: CheckedForm) -> Response:
    page = _session_new_page(request, user.username, db, study_id)
    try:
        groups = parse_groups(form, participant_ids=[pid for pid, _ in page.participants],
                              n_groups=page.n_groups)
        data = SessionCreate(study_id=study_id, session_date=parse_date(form), groups=groups)
        with db.write() as s:
            session = sessions_svc.start_session(db=s, data=data, actor=actor(user))
    except (FormError, Invalid, Conflict) as exc:
        errors = _form_errors(exc, conflict_field="groups")
        chosen = {
            pid: int(text(form, f"group_{pid}"))
            for pid, _ in page.participants
            if text(form, f"group_{pid}").isdigit()
        }
        page = _session_new_page(request, user.username, db, study_id, errors=errors,
                                 assignment=chosen or {-1: -1})
        return render(request, page, status_code=422)
    return _see_other(f"/console/sessions/{session.id}")


@router.get("/console/sessions/{session_id}", response_class=HTMLResponse)
def run_sheet(request: Request, session_id: int, user: CurrentUser, db: DatabaseDep,
              blind: Annotated[int, Query(ge=0, le=1)] = 1) -> HTMLResponse:
    """The day's run sheet. ``blind=1`` (default) shows planners only as their codes: the
    view that may face participants; ``blind=0`` adds the planner names."""
    with db.read() as s:
        try:
            session = sessions_svc.get_session(db=s, session_id=session_id)
            detail, progress = views.session_progress(db=s, session_id=session_id)
            study = studies_svc.get_study(db=s, study_id=session.study_id)
        except NotFound as exc:
            raise _not_found(exc) from exc
    rows = views.run_sheet_rows(detail, blind=bool(blind),
                                n_groups=study.get_protocol().n_groups)
    next_trial = next((r for r in rows if not r.marked), None)
    page = RunSheetPage(
        user=user.username,
        csrf_token=csrf_token(request),
        study_id=study.id or 0,
        session_id=session_id,
        session_date=session.session_date.isoformat(),
        status=session.status.value,
        blind=bool(blind),
        groups=[(g.label, list(g.participant_codes)) for g in detail.groups],
        rows=rows,
        next_trial=next_trial,
        progress=progress,
        status_moves=SESSION_MOVES.get(session.status.value, []),
    )
    return render(request, page)


@router.get("/console/sessions/{session_id}/progress", response_class=HTMLResponse)
def session_progress_partial(request: Request, session_id: int, user: CurrentUser,
                             db: DatabaseDep) -> HTMLResponse:
    """The live-progress partial the run sheet fetches every few seconds."""
    with db.read() as s:
        try:
            _, progress = views.session_progress(db=s, session_id=session_id)
        except NotFound as exc:
            raise _not_found(exc) from exc
    resp = templates.TemplateResponse(request, "console/_progress.html",
                                      {"progress": progress})
    resp.headers["Cache-Control"] = "no-store"
    return resp


@router.post("/console/sessions/{session_id}/status")
def session_status(request: Request, session_id: int, user: CurrentWriter, db: DatabaseDep,
                   form: CheckedForm) -> Response:
    """End a session (running -> completed|aborted) or record a no-show (scheduled ->
    no_show|aborted), with a reason (audited); 409 on an impossible move."""
    try:
        status = SessionStatus(text(form, "status"))
    except ValueError as exc:
        raise HTTPException(status_code=422, detail="status: unknown session status") from exc
    reason = text(form, "reason")
    if not reason:
        raise HTTPException(status_code=422, detail="reason: say why the session ends")
    try:
        with db.write() as s:
            sessions_svc.update_session(db=s, session_id=session_id, actor=actor(user),
                                        data=SessionUpdate(status=status, reason=reason))
    except NotFound as exc:
        raise _not_found(exc) from exc
    except Conflict as exc:
        raise HTTPException(status_code=409, detail=exc.message) from exc
    return _see_other(f"/console/sessions/{session_id}")


@router.post("/console/trials/{trial_id}/mark")
def trial_mark(request: Request, trial_id: int, user: CurrentWriter, db: DatabaseDep,
               form: CheckedForm) -> Response:
    """Record a trial's manual outcome (completed or aborted, with notes).

    A trial still ``scheduled`` is moved through ``running`` first (the backend's state
    machine has no direct scheduled -> completed step; request R5). On a trial already
    marked only the notes/outcome change, with a reason (audited).
    """
    try:
        status = TrialStatus(text(form, "status"))
    except ValueError as exc:
        raise HTTPException(status_code=422, detail="status: completed or aborted") from exc
    if status not in (TrialStatus.completed, TrialStatus.aborted):
        raise HTTPException(status_code=422, detail="status: completed or aborted")
    outcome_raw = text(form, "outcome")
    try:
        outcome = TrialOutcome(outcome_raw) if outcome_raw else None
    except ValueError as exc:
        raise HTTPException(status_code=422, detail=f"outcome: unknown {outcome_raw!r}") from exc
    notes = text(form, "notes")
    reason = text(form, "reason")
    blind = text(form, "blind", "1") or "1"
    try:
        with db.write() as s:
            trial = sessions_svc.get_trial(db=s, trial_id=trial_id)
            if trial.status in (TrialStatus.completed, TrialStatus.aborted):
                if not reason:
                    raise HTTPException(status_code=422,
                                        detail="reason: say why a marked trial changes")
                data = TrialUpdate(status=trial.status, outcome=outcome, notes=notes,
                                   reason=reason)
            else:
                if trial.status is TrialStatus.scheduled and status is TrialStatus.completed:
                    sessions_svc.mark_trial(db=s, trial_id=trial_id, actor=actor(user),
                                            data=TrialUpdate(status=TrialStatus.running))
                data = TrialUpdate(status=status, outcome=outcome, notes=notes, reason=reason)
            sessions_svc.mark_trial(db=s, trial_id=trial_id, data=data, actor=actor(user))
    except NotFound as exc:
        raise _not_found(exc) from exc
    except Conflict as exc:
        raise HTTPException(status_code=409, detail=exc.message) from exc
    return _see_other(f"/console/sessions/{trial.session_id}?blind={blind}#next-trial")
