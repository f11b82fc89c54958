"""Console part of the matching simulation (``console/_simjobs.html`` on the study page).

- ``GET /console/studies/{id}/simjobs/panel``: the live part (progress of the running job,
  past jobs with their summary tables, cancel buttons), refreshed by ``static/refresh.js``;
  the study page renders the same panel inline through the Jinja global ``simjobs_panel``.
- ``POST /console/studies/{id}/simjobs``: start a job (form: seeds, benchmark trials,
  benchmark scenes); a second start while one runs shows the study page with the 409 message.
- ``POST /console/studies/{id}/simjobs/{job_id}/cancel``: cancel.
Observers see the panel without the form and the cancel buttons (and get 403 on the POSTs).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

from fastapi import APIRouter, Request
from fastapi.responses import HTMLResponse, Response
from markupsafe import Markup
from pydantic import ValidationError

from studyapp.api.deps import study_permissions
from studyapp.api.routes.simjobs import workers_of
from studyapp.core.security import csrf_token
from studyapp.errors import Conflict, Invalid, NotFound
from studyapp.models import DbId
from studyapp.models.simjobs import SimJobCreate, SimJobPublic
from studyapp.services import simjobs as svc
from studyapp.web.deps import CheckedForm, CurrentUser, CurrentWriter, DatabaseDep, actor
from studyapp.web.render import render, templates
from studyapp.web.responses import http_error, see_other
from studyapp.web.studies import study_page

router = APIRouter()

REFRESH_MS = 3000


@dataclass(frozen=True, kw_only=True)
class SimJobsPanel:
    """``console/_simjobs_panel.html``: the study's jobs (newest first, with their summary
    rows), whether one is live, and whether this user may cancel."""

    template: ClassVar[str] = "console/_simjobs_panel.html"
    study_id: int
    csrf_token: str
    can_write: bool
    jobs: list[SimJobPublic] = field(default_factory=list)

    @property
    def live(self) -> SimJobPublic | None:
        return next((j for j in self.jobs if j.status.value in ("queued", "running")), None)


def panel(request: Request, study_id: DbId) -> SimJobsPanel:
    """The panel's context for the signed-in user of ``request``."""
    user = getattr(request.state, "user", None)
    with request.app.state.database.read() as session:
        jobs = [svc.to_public(j) for j in svc.list_jobs(session=session, study_id=study_id)]
    # the request's study permission (the decision behind the server's 403), not the global role:
    # a study observer with an experimenter account sees no cancel button
    return SimJobsPanel(study_id=study_id, csrf_token=csrf_token(request), jobs=jobs,
                        can_write=user is not None and study_permissions(request).write)


def panel_markup(request: Request, study_id: DbId) -> Markup:
    """The panel rendered for the study page (the ``simjobs_panel`` Jinja global)."""
    page = panel(request, study_id)
    html = templates.get_template(page.template).render(page=page, csrf_token=page.csrf_token)
    return Markup(html)  # a template render (autoescaped)


templates.env.globals["simjobs_panel"] = panel_markup
templates.env.globals["simjobs_refresh_ms"] = REFRESH_MS


@router.get("/console/studies/{study_id}/simjobs/panel", response_class=HTMLResponse)
def simjobs_panel(request: Request, study_id: DbId, user: CurrentUser) -> HTMLResponse:
    try:
        page = panel(request, study_id)
    except NotFound as exc:
        raise http_error(exc) from exc
    return render(request, page)


def _form_errors(exc: ValidationError) -> dict[str, str]:
    return {f"simjob_{e['loc'][0]}" if e["loc"] else "simjob": e["msg"] for e in exc.errors()}


@router.post("/console/studies/{study_id}/simjobs", response_class=HTMLResponse)
def simjob_start(*, request: Request, study_id: DbId, user: CurrentWriter, database: DatabaseDep,
                 form: CheckedForm) -> Response:
    raw: dict[str, Any] = {k: form.get(k) for k in ("seeds", "bench_trials", "bench_source")
                           if form.get(k) not in (None, "")}
    raw["camera"] = form.get("camera") is not None  # a checkbox: sent only when ticked
    try:
        data = SimJobCreate.model_validate(raw)
    except ValidationError as exc:
        return render(request, study_page(request, user.username, database, study_id,
                                          errors=_form_errors(exc)), status_code=422)
    try:
        with database.write() as session:
            job = svc.start_job(session=session, study_id=study_id, data=data,
                                actor=actor(user), settings=request.app.state.settings,
                                workers=workers_of(request.app))
    except NotFound as exc:
        raise http_error(exc) from exc
    except (Conflict, Invalid) as exc:
        return render(request, study_page(request, user.username, database, study_id,
                                          errors={"simjob": exc.message}),
                      status_code=exc.status_code)
    return see_other(f"/console/studies/{study_id}?simjob={job.id}#simjobs")


@router.post("/console/studies/{study_id}/simjobs/{job_id}/cancel",
             response_class=HTMLResponse)
def simjob_cancel(*, request: Request, study_id: DbId, job_id: DbId, user: CurrentWriter,
                  database: DatabaseDep, form: CheckedForm) -> Response:
    try:
        with database.write() as session:
            svc.cancel_job(session=session, study_id=study_id, job_id=job_id)
    except NotFound as exc:
        raise http_error(exc) from exc
    except Conflict as exc:
        return render(request, study_page(request, user.username, database, study_id,
                                          errors={"simjob": exc.message}), status_code=409)
    return see_other(f"/console/studies/{study_id}#simjobs")
