"""Console pages of a session: start (groups), run sheet, live progress, end, mark trials."""

from __future__ import annotations

import datetime as dt
from typing import Annotated

from fastapi import APIRouter, HTTPException, Query, Request
from fastapi.responses import HTMLResponse, Response

from studyapp.core.security import csrf_token
from studyapp.errors import Conflict, FormError, Invalid, NotFound
from studyapp.models import (
    DbId,
    SessionCreate,
    SessionStatus,
    SessionUpdate,
    TrialOutcome,
    TrialStatus,
    TrialUpdate,
)
from studyapp.services import design as design_svc
from studyapp.services import robot as robot_svc
from studyapp.services import sessions as sessions_svc
from studyapp.services import studies as studies_svc
from studyapp.web import views
from studyapp.web.deps import (
    CheckedForm,
    CurrentUser,
    CurrentWriter,
    DatabaseDep,
    StudyWriter,
    actor,
    study_permissions,
)
from studyapp.web.forms import parse_date, parse_groups, text
from studyapp.web.pages import RunSheetPage, SessionNewPage
from studyapp.web.render import render, templates
from studyapp.web.responses import form_errors, http_error, see_other

router = APIRouter()

#: what the run sheet's end-session form offers (the backend's state machine allows these)
SESSION_MOVES: dict[str, list[str]] = {
    "scheduled": ["no_show", "aborted"],
    "running": ["completed", "aborted"],
}


def _session_new_page(request: Request, user: str, database: DatabaseDep, study_id: DbId, *,
                      errors: dict[str, str] | None = None,
                      assignment: dict[int, int] | None = None) -> SessionNewPage:
    with database.read() as session:
        try:
            study = studies_svc.get_study(session=session, study_id=study_id)
        except NotFound as exc:
            raise http_error(exc) from exc
        proto = study.get_protocol()
        people = [(p.id or 0, p.code) for p in
                  sessions_svc.joinable_participants(session=session, study_id=study_id)]
        warning = design_svc.start_warning(session=session, study_id=study_id)
    return SessionNewPage(
        user=user, csrf_token=csrf_token(request), study_id=study_id, study_name=study.name,
        n_groups=proto.n_groups, group_size=proto.group_size, participants=people,
        session_date=dt.date.today().isoformat(), errors=errors or {},
        assignment=assignment or {}, balance_warning=warning,
    )


@router.get("/console/studies/{study_id}/sessions/new", response_class=HTMLResponse)
def session_new(request: Request, study_id: DbId, user: StudyWriter,
                database: DatabaseDep) -> HTMLResponse:
    return render(request, _session_new_page(request, user.username, database, study_id))


@router.post("/console/studies/{study_id}/sessions", response_class=HTMLResponse)
def session_start(request: Request, study_id: DbId, user: CurrentWriter, database: DatabaseDep,
                  form: CheckedForm) -> Response:
    page = _session_new_page(request, user.username, database, study_id)
    try:
        if page.balance_warning and text(form, "start_unbalanced") != "yes":
            raise FormError({"start_unbalanced": "the design would end unbalanced: tick the "
                             "box to start anyway"})
        groups = parse_groups(form, participant_ids=[pid for pid, _ in page.participants],
                              n_groups=page.n_groups)
        data = SessionCreate(study_id=study_id, session_date=parse_date(form), groups=groups)
        with database.write() as session:
            started = sessions_svc.start_session(session=session, data=data, actor=actor(user))
    except (FormError, Invalid, Conflict) as exc:
        chosen = {
            pid: int(text(form, f"group_{pid}"))
            for pid, _ in page.participants
            if text(form, f"group_{pid}").isdigit()
        }
        page = _session_new_page(request, user.username, database, study_id,
                                 errors=form_errors(exc, conflict_field="groups"),
                                 assignment=chosen or {-1: -1})
        return render(request, page, status_code=422)
    return see_other(f"/console/sessions/{started.id}")


@router.get("/console/sessions/{session_id}", response_class=HTMLResponse)
def run_sheet(request: Request, session_id: DbId, user: CurrentUser, database: DatabaseDep,
              blind: Annotated[int, Query(ge=0, le=1)] = 1) -> HTMLResponse:
    """The day's run sheet. ``blind=1`` (default) shows planners only as their codes: the
    view that may face participants; ``blind=0`` adds the planner names."""
    with database.read() as session:
        try:
            study_session = sessions_svc.get_session(session=session, session_id=session_id)
            detail, progress = views.session_progress(session=session, session_id=session_id)
            study = studies_svc.get_study(session=session, study_id=study_session.study_id)
            has_robot = robot_svc.get_settings(session=session, study_id=study.id or 0) is not None
        except NotFound as exc:
            raise http_error(exc) from exc
    rows = views.run_sheet_rows(detail, blind=bool(blind),
                                n_groups=study.get_protocol().n_groups)
    page = RunSheetPage(
        user=user.username,
        csrf_token=csrf_token(request),
        study_id=study.id or 0,
        session_id=session_id,
        session_date=study_session.session_date.isoformat(),
        status=study_session.status.value,
        blind=bool(blind),
        groups=[(g.label, list(g.participant_codes)) for g in detail.groups],
        rows=rows,
        next_trial=next((r for r in rows if not r.marked), None),
        progress=progress,
        status_moves=SESSION_MOVES.get(study_session.status.value, []),
        unmarked=sum(not r.marked for r in rows),
        can_reopen=study_permissions(request).reopen and study_session.status in (
            SessionStatus.completed, SessionStatus.aborted),
        robot=has_robot,
    )
    return render(request, page)


@router.get("/console/sessions/{session_id}/progress", response_class=HTMLResponse)
def session_progress_partial(request: Request, session_id: DbId, user: CurrentUser,
                             database: DatabaseDep) -> HTMLResponse:
    """The live-progress partial the run sheet fetches every few seconds."""
    with database.read() as session:
        try:
            _, progress = views.session_progress(session=session, session_id=session_id)
        except NotFound as exc:
            raise http_error(exc) from exc
    resp = templates.TemplateResponse(request, "console/_progress.html",
                                      {"progress": progress})
    resp.headers["Cache-Control"] = "no-store"
    return resp


@router.post("/console/sessions/{session_id}/status")
def session_status(request: Request, session_id: DbId, user: CurrentWriter,
                   database: DatabaseDep, form: CheckedForm) -> Response:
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
        with database.write() as session:
            sessions_svc.update_session(session=session, session_id=session_id, actor=actor(user),
                                        data=SessionUpdate(
                status=status, reason=reason,
                confirm_unmarked=text(form, "confirm_unmarked") == "yes"))
    except (NotFound, Conflict, Invalid) as exc:
        raise http_error(exc) from exc
    return see_other(f"/console/sessions/{session_id}")


@router.post("/console/sessions/{session_id}/reopen")
def session_reopen(request: Request, session_id: DbId, user: CurrentWriter,
                   database: DatabaseDep, form: CheckedForm) -> Response:
    """An admin reopens an ended session (reason required, audited); 403 for others."""
    if not study_permissions(request).reopen:
        raise HTTPException(status_code=403, detail="only an admin can reopen a session")
    try:
        with database.write() as session:
            sessions_svc.reopen_session(session=session, session_id=session_id,
                                        reason=text(form, "reason"), actor=actor(user))
    except (NotFound, Conflict, Invalid) as exc:
        raise http_error(exc) from exc
    return see_other(f"/console/sessions/{session_id}")


@router.post("/console/trials/{trial_id}/start")
def trial_start(request: Request, trial_id: DbId, user: CurrentWriter, database: DatabaseDep,
                form: CheckedForm) -> Response:
    """Start a trial, or re-run an aborted or interrupted one as a new attempt: records the
    start time (:func:`studyapp.services.sessions.mark_trial` to ``running``). 409 when the
    study has a robot: then trials start through it (the run sheet's button posts there)."""
    blind = text(form, "blind", "1") or "1"
    try:
        with database.write() as session:
            robot_svc.manual_start_allowed(session=session, trial_id=trial_id)
            trial = sessions_svc.mark_trial(session=session, trial_id=trial_id, actor=actor(user),
                                            data=TrialUpdate(status=TrialStatus.running,
                                                             reason=text(form, "reason")))
    except (NotFound, Conflict, Invalid) as exc:
        raise http_error(exc) from exc
    return see_other(f"/console/sessions/{trial.session_id}?blind={blind}#next-trial")


@router.post("/console/trials/{trial_id}/mark")
def trial_mark(request: Request, trial_id: DbId, user: CurrentWriter, database: DatabaseDep,
               form: CheckedForm) -> Response:
    """Record a trial's manual outcome (completed or aborted, with notes), or correct a
    marked trial's notes with a reason: :func:`studyapp.services.sessions.record_trial_outcome`.
    """
    try:
        status = TrialStatus(text(form, "status"))
    except ValueError as exc:
        raise HTTPException(status_code=422, detail="status: completed or aborted") from exc
    outcome_raw = text(form, "outcome")
    try:
        outcome = TrialOutcome(outcome_raw) if outcome_raw else None
    except ValueError as exc:
        raise HTTPException(status_code=422, detail=f"outcome: unknown {outcome_raw!r}") from exc
    blind = text(form, "blind", "1") or "1"
    try:
        with database.write() as session:
            trial = sessions_svc.record_trial_outcome(
                session=session, trial_id=trial_id, status=status, outcome=outcome,
                notes=text(form, "notes"), reason=text(form, "reason"), actor=actor(user))
    except (NotFound, Conflict, Invalid) as exc:
        raise http_error(exc) from exc
    return see_other(f"/console/sessions/{trial.session_id}?blind={blind}#next-trial")
