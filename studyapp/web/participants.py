"""Console pages of a participant: register (with consent), view, new rating link, withdraw."""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import HTMLResponse, Response

from studyapp.core.security import csrf_token
from studyapp.errors import Conflict, Invalid, NotFound
from studyapp.models import ParticipantCreate, WithdrawMode
from studyapp.services import participants as participants_svc
from studyapp.services import ratings as ratings_svc
from studyapp.web import views
from studyapp.web.deps import CheckedForm, CurrentUser, CurrentWriter, DatabaseDep, actor
from studyapp.web.forms import text
from studyapp.web.pages import ParticipantPage
from studyapp.web.render import render
from studyapp.web.responses import http_error, see_other
from studyapp.web.studies import study_page

router = APIRouter()


def participant_page(request: Request, user: str, database: DatabaseDep, participant_id: int,
                     *, token: str | None = None, errors: dict[str, str] | None = None,
                     flash: str | None = None) -> ParticipantPage:
    """The participant page's context; ``token`` (just issued) adds the link and QR code."""
    with database.read() as session:
        try:
            p = participants_svc.get_participant(session=session, participant_id=participant_id)
        except NotFound as exc:
            raise http_error(exc) from exc
        n_ratings = ratings_svc.count_ratings(session=session, participant_id=participant_id)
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
                         database: DatabaseDep, form: CheckedForm) -> Response:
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
            with database.write() as session:
                p, token = participants_svc.register_participant(
                    session=session,
                    data=ParticipantCreate(study_id=study_id, consent_version=consent_version,
                                           consent_given=True),
                    actor=actor(user),
                )
        except NotFound as exc:
            raise http_error(exc) from exc
        except Invalid as exc:
            errors[exc.field] = exc.reason
    if errors:
        page = study_page(request, user.username, database, study_id, errors=errors)
        return render(request, page, status_code=422)
    return render(request, participant_page(request, user.username, database, p.id or 0,
                                            token=token, flash=f"Registered {p.code}."))


@router.get("/console/participants/{participant_id}", response_class=HTMLResponse)
def participant_detail(request: Request, participant_id: int, user: CurrentUser,
                       database: DatabaseDep) -> HTMLResponse:
    return render(request, participant_page(request, user.username, database, participant_id))


@router.post("/console/participants/{participant_id}/link", response_class=HTMLResponse)
def participant_new_link(request: Request, participant_id: int, user: CurrentWriter,
                         database: DatabaseDep, form: CheckedForm) -> Response:
    """Issue a new rating token (the old link stops working), audited."""
    try:
        with database.write() as session:
            _p, token = participants_svc.reissue_token(
                session=session, participant_id=participant_id, actor=actor(user)
            )
    except (NotFound, Conflict) as exc:
        raise http_error(exc) from exc
    page = participant_page(request, user.username, database, participant_id, token=token,
                            flash="New rating link issued; the old one no longer works.")
    return render(request, page)


@router.post("/console/participants/{participant_id}/withdraw", response_class=HTMLResponse)
def participant_withdraw(request: Request, participant_id: int, user: CurrentWriter,
                         database: DatabaseDep, form: CheckedForm) -> Response:
    reason = text(form, "reason")
    errors: dict[str, str] = {}
    if not reason:
        errors["reason"] = "a reason is required (it is audited)"
    try:
        mode = WithdrawMode(text(form, "mode"))
    except ValueError:
        errors["mode"] = "choose keep or delete"
    if not errors:
        try:
            with database.write() as session:
                participants_svc.withdraw_participant(
                    session=session, participant_id=participant_id, mode=mode, actor=actor(user),
                    reason=reason,
                )
        except NotFound as exc:
            raise http_error(exc) from exc
        except Conflict as exc:
            errors["mode"] = exc.message
    if errors:
        page = participant_page(request, user.username, database, participant_id,
                                errors=errors)
        return render(request, page, status_code=422)
    return see_other(f"/console/participants/{participant_id}")
