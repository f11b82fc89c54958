"""Console pages for planning a study: the power estimate and the pre-registration.

``GET /console/studies/{id}/power`` (:mod:`studyapp.reports.power`) and
``GET /console/studies/{id}/prereg`` (:mod:`studyapp.reports.prereg`; ``?format=md`` for
Markdown), both with ``?download=1`` to save the file; ``reps``, ``boot`` and ``seed`` set the
simulation (bounded, so one request stays short; a bad value is a 422 naming it). A study
without pilot ratings answers the power page with 422 saying so; the pre-registration is
written without its sample-size section.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Literal

from fastapi import APIRouter, HTTPException, Query
from fastapi.responses import HTMLResponse, Response

from analysis.errors import AnalysisError
from studyapp.errors import NotFound
from studyapp.models import DbId
from studyapp.web.deps import CurrentUser, DatabaseDep
from studyapp.web.responses import http_error, self_contained_html

if TYPE_CHECKING:
    from analysis.stats.power import PowerOptions

router = APIRouter()

Reps = Annotated[int, Query(ge=50, le=5000, description="simulated studies per N")]
Boot = Annotated[int, Query(ge=0, le=500, description="bootstrap pilots (0: none)")]
Seed = Annotated[int, Query(ge=0, le=2**31 - 1)]


def _options(reps: int, boot: int) -> PowerOptions:
    from analysis.stats.power import PowerOptions  # scipy loads on first use, not at start

    return PowerOptions(reps=reps, n_boot=boot)


def _attachment(name: str, download: bool) -> dict[str, str]:
    return {"Content-Disposition": f'attachment; filename="{name}"'} if download else {}


@router.get("/console/studies/{study_id}/power", response_class=HTMLResponse)
def study_power(study_id: DbId, *, user: CurrentUser, database: DatabaseDep,
                download: bool = False, reps: Reps = 1000, boot: Boot = 100,
                seed: Seed = 0) -> Response:
    """The power report of the study's pilot ratings, in the browser or as a file."""
    from studyapp.reports.power import build_power_report

    with database.read() as session, tempfile.TemporaryDirectory() as tmp:
        try:
            path, _plan = build_power_report(session, study_id, Path(tmp) / "power.html",
                                             options=_options(reps, boot),
                                             seed=seed)
        except NotFound as exc:
            raise http_error(exc) from exc
        except AnalysisError as exc:
            raise HTTPException(status_code=422, detail=str(exc)) from exc
        html = path.read_text(encoding="utf-8")
    return self_contained_html(html, _attachment(f"study-{study_id}-power.html", download))


@router.get("/console/studies/{study_id}/prereg", response_class=HTMLResponse)
def study_prereg(study_id: DbId, *, user: CurrentUser, database: DatabaseDep,
                 format: Literal["html", "md"] = "html", download: bool = False,
                 reps: Reps = 1000, boot: Boot = 100, seed: Seed = 0) -> Response:
    """The pre-registration generated from the study definition (HTML or Markdown)."""
    from studyapp.reports.prereg import build_prereg

    with database.read() as session, tempfile.TemporaryDirectory() as tmp:
        try:
            path = build_prereg(session, study_id, Path(tmp) / f"prereg.{format}",
                                options=_options(reps, boot),
                                seed=seed)
        except NotFound as exc:
            raise http_error(exc) from exc
        text = path.read_text(encoding="utf-8")
    headers = _attachment(f"study-{study_id}-prereg.{format}", download)
    if format == "md":
        return Response(text, media_type="text/markdown; charset=utf-8", headers=headers)
    return self_contained_html(text, headers)
