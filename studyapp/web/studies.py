"""Console pages of a study: create, view (participants, sessions, balance, exports), edit."""

from __future__ import annotations

import secrets

from fastapi import APIRouter, Request
from fastapi.responses import HTMLResponse, Response

from studyapp.core.security import csrf_token
from studyapp.errors import Conflict, FormError, Invalid, NotFound
from studyapp.models import DbId, paper_protocol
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
from studyapp.web.forms import (
    parse_study_create,
    parse_study_update,
    study_values,
    values_from_protocol,
)
from studyapp.web.pages import StudyFormPage, StudyPage
from studyapp.web.render import render
from studyapp.web.responses import form_errors, http_error, see_other, self_contained_html

router = APIRouter()


@router.get("/console/studies/new", response_class=HTMLResponse)
def study_new(request: Request, user: CurrentWriter) -> HTMLResponse:
    page = StudyFormPage(
        user=user.username, csrf_token=csrf_token(request), study_id=None,
        action_url="/console/studies",
        values=values_from_protocol("Field study (paper)", "", paper_protocol()),
    )
    return render(request, page)


@router.post("/console/studies", response_class=HTMLResponse)
def study_create(request: Request, user: CurrentWriter, database: DatabaseDep,
                 form: CheckedForm) -> Response:
    try:
        data = parse_study_create(form)
        with database.write() as session:
            study = studies_svc.create_study(session=session, data=data, actor=actor(user),
                                             owner_id=user.id)
    except (FormError, Invalid) as exc:
        page = StudyFormPage(
            user=user.username, csrf_token=csrf_token(request), study_id=None,
            action_url="/console/studies", values=study_values(form),
            errors=form_errors(exc, conflict_field="form"),
        )
        return render(request, page, status_code=422)
    return see_other(f"/console/studies/{study.id}")


def study_page(request: Request, user: str, database: DatabaseDep, study_id: DbId, *,
               errors: dict[str, str] | None = None, flash: str | None = None) -> StudyPage:
    """The study page's context (404 for an unknown study)."""
    with database.read() as session:
        try:
            study = studies_svc.get_study(session=session, study_id=study_id)
        except NotFound as exc:
            raise http_error(exc) from exc
        sessions = views.session_rows(session=session, study=study)
        members, candidates = views.member_views(session=session, study_id=study.id or 0,
                                                 manage=study_permissions(request).manage)
        return StudyPage(
            user=user,
            csrf_token=csrf_token(request),
            flash=flash,
            study_id=study.id or 0,
            name=study.name,
            version=study.version,
            protocol_summary=views.protocol_summary(study),
            consent_version=request.app.state.settings.consent_version,
            participants=views.participant_rows(session=session, study_id=study.id or 0),
            sessions=sessions,
            balance=views.balance_view(session=session, study_id=study.id or 0),
            status=views.study_status(sessions, sessions_svc.balance(
                session=session, study_id=study.id or 0)),
            exports=views.export_links(study),
            errors=errors or {},
            demographics=[(d.key, d.label, list(d.choices))
                          for d in study.get_protocol().demographics],
            registration_key=secrets.token_urlsafe(16),
            members=members,
            candidates=candidates,
        )


@router.get("/console/studies/{study_id}", response_class=HTMLResponse)
def study_detail(request: Request, study_id: DbId, user: CurrentUser,
                 database: DatabaseDep) -> HTMLResponse:
    return render(request, study_page(request, user.username, database, study_id))


@router.get("/console/studies/{study_id}/edit", response_class=HTMLResponse)
def study_edit_page(request: Request, study_id: DbId, user: StudyWriter,
                    database: DatabaseDep) -> HTMLResponse:
    with database.read() as session:
        try:
            study = studies_svc.get_study(session=session, study_id=study_id)
        except NotFound as exc:
            raise http_error(exc) from exc
    page = StudyFormPage(
        user=user.username, csrf_token=csrf_token(request), study_id=study_id,
        action_url=f"/console/studies/{study_id}/edit",
        values=values_from_protocol(study.name, study.description, study.get_protocol()),
    )
    return render(request, page)


@router.post("/console/studies/{study_id}/edit", response_class=HTMLResponse)
def study_edit(request: Request, study_id: DbId, user: CurrentWriter, database: DatabaseDep,
               form: CheckedForm) -> Response:
    try:
        with database.write() as session:
            current = studies_svc.get_study(session=session, study_id=study_id)
            data = parse_study_update(form, current=current.get_protocol())
            study = studies_svc.edit_study(session=session, study_id=study_id, data=data,
                                           actor=actor(user))
    except NotFound as exc:
        raise http_error(exc) from exc
    except (FormError, Invalid, Conflict) as exc:
        page = StudyFormPage(
            user=user.username, csrf_token=csrf_token(request), study_id=study_id,
            action_url=f"/console/studies/{study_id}/edit", values=study_values(form),
            errors=form_errors(exc, conflict_field="form"),
        )
        return render(request, page, status_code=409 if isinstance(exc, Conflict) else 422)
    return see_other(f"/console/studies/{study.id}")


@router.get("/console/studies/{study_id}/report", response_class=HTMLResponse)
def study_report(study_id: DbId, user: CurrentUser, database: DatabaseDep,
                 download: bool = False) -> Response:
    """The study report (``studyapp.reports.study``) in the browser, or as a file to save."""
    import tempfile
    from pathlib import Path

    from studyapp.reports.study import build_study_report

    with database.read() as session, tempfile.TemporaryDirectory() as tmp:
        try:
            path = build_study_report(session, study_id, Path(tmp) / "report.html")
        except NotFound as exc:
            raise http_error(exc) from exc
        html = path.read_text(encoding="utf-8")
    headers = ({"Content-Disposition": f'attachment; filename="study-{study_id}-report.html"'}
               if download else {})
    return self_contained_html(html, headers)
