"""Console pages of a participant: register (with consent), view, new rating link, withdraw."""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import HTMLResponse, Response
from pydantic import ValidationError

from studyapp.api.deps import public_url
from studyapp.core.security import csrf_token
from studyapp.errors import AlreadyRegistered, Conflict, Invalid, NotFound
from studyapp.models import DbId, ParticipantCreate, WithdrawMode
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


def participant_page(request: Request, user: str, database: DatabaseDep, participant_id: DbId,
                     *, token: str | None = None, errors: dict[str, str] | None = None,
                     flash: str | None = None) -> ParticipantPage:
    """The participant page's context; ``token`` (just issued) adds the link and QR code."""
    with database.read() as session:
        try:
            p = participants_svc.get_participant(session=session, participant_id=participant_id)
        except NotFound as exc:
            raise http_error(exc) from exc
        n_ratings = ratings_svc.count_ratings(session=session, participant_id=participant_id)
    url = public_url(request, f"/r/{token}") if token else None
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


#: the login-session key holding a just-issued rating link until the participant page shows it
NEW_LINK_KEY = "new_rating_link"


@router.post("/console/studies/{study_id}/participants", response_class=HTMLResponse)
def participant_register(request: Request, study_id: DbId, user: CurrentWriter,
                         database: DatabaseDep, form: CheckedForm) -> Response:
    """Register with consent and the study's demographics, then redirect (303) to the
    participant page (POST-redirect-GET): the rating link waits in the signed login-session
    cookie, never in a URL or a log, and the page shows it (and its QR code) once. A resent
    form (same ``registration_key``) adds nobody and leads to the first registration."""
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
                    data=ParticipantCreate(
                        study_id=study_id, consent_version=consent_version, consent_given=True,
                        demographics={k.removeprefix("demo_"): v for k, v in form.items()
                                      if k.startswith("demo_") and isinstance(v, str)},
                        registration_key=text(form, "registration_key") or None),
                    actor=actor(user),
                )
        except NotFound as exc:
            raise http_error(exc) from exc
        except AlreadyRegistered as exc:
            return see_other(f"/console/participants/{exc.participant_id}")
        except Invalid as exc:
            errors[exc.field] = exc.reason
        except ValidationError as exc:
            errors["registration_key"] = exc.errors()[0]["msg"]
    if errors:
        page = study_page(request, user.username, database, study_id, errors=errors)
        return render(request, page, status_code=422)
    request.session[NEW_LINK_KEY] = {"participant_id": p.id, "token": token}
    return see_other(f"/console/participants/{p.id}")


@router.get("/console/participants/{participant_id}", response_class=HTMLResponse)
def participant_detail(request: Request, participant_id: DbId, user: CurrentUser,
                       database: DatabaseDep) -> HTMLResponse:
    """The participant page; right after registration it shows the new rating link once
    (taken out of the login session, so a reload no longer shows it)."""
    fresh = request.session.get(NEW_LINK_KEY)
    token = None
    if isinstance(fresh, dict) and fresh.get("participant_id") == participant_id:
        token = str(request.session.pop(NEW_LINK_KEY)["token"])
    page = participant_page(request, user.username, database, participant_id, token=token,
                            flash="Registered; give the participant this link." if token
                            else None)
    resp = render(request, page)
    resp.headers["Cache-Control"] = "no-store"
    return resp


@router.post("/console/participants/{participant_id}/link", response_class=HTMLResponse)
def participant_new_link(request: Request, participant_id: DbId, user: CurrentWriter,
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
def participant_withdraw(request: Request, participant_id: DbId, user: CurrentWriter,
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
