"""Robot console (HTML): attach a ROS 2 bag recorded on the robot to a trial of a session
(the form on the session's robot page, ``_partials/bag_upload.html``). The route calls the
bag import service (:func:`studyapp.bags.import_upload`), as the JSON route does, and shows
the run it made with the import's warnings, or the refusal (nothing stored)."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import ClassVar

import anyio.to_thread
from fastapi import APIRouter, HTTPException, Request
from fastapi.responses import HTMLResponse
from starlette.datastructures import UploadFile

from studyapp import bags
from studyapp.api.deps import SettingsDep
from studyapp.core.security import csrf_token
from studyapp.errors import Invalid, StudyAppError
from studyapp.models import DbId
from studyapp.models.robot import RobotRun
from studyapp.services import sessions as sessions_svc
from studyapp.web.deps import CheckedForm, CurrentWriter, DatabaseDep, actor
from studyapp.web.forms import text
from studyapp.web.pages import ConsoleContext
from studyapp.web.render import render

router = APIRouter()


@dataclass(frozen=True, kw_only=True)
class BagImportPage(ConsoleContext):
    """``console/bag_import.html``: the run made from the bag (``run``, ``warnings``) or why
    the bag was refused (``error``, with the HTTP status of the page), and the form again."""

    template: ClassVar[str] = "console/bag_import.html"
    session_id: int
    bag_trial: int | None = None
    filename: str = ""
    run: RobotRun | None = None
    warnings: list[str] = field(default_factory=list)
    error: str | None = None


def _trial_id(database: DatabaseDep, session_id: int, number: str) -> int:
    """The id of trial ``number`` (1-based, as the run sheet counts) of the session."""
    with database.read() as s:
        detail = sessions_svc.session_detail(session=s, session_id=session_id)
    by_seq = {t.seq + 1: t.id for b in detail.blocks for t in b.trials}
    try:
        n = int(number)
    except ValueError:
        n = 0
    if n not in by_seq:
        raise Invalid(f"a trial number 1 to {len(by_seq)} of this session, got {number!r}",
                      field="trial")
    return by_seq[n] or 0


@router.post("/console/sessions/{session_id}/robot/bag", response_class=HTMLResponse)
async def bag_attach(request: Request, *, session_id: DbId, user: CurrentWriter,
                     database: DatabaseDep, settings: SettingsDep,
                     form: CheckedForm) -> HTMLResponse:
    """Attach the uploaded bag to trial ``trial`` of the session (a new attempt)."""
    upload = form.get("upload")
    number = text(form, "trial")
    base = BagImportPage(user=user.username, csrf_token=csrf_token(request),
                         session_id=session_id)
    if not isinstance(upload, UploadFile) or not upload.filename:
        return render(request, replace(base, error="upload: choose a bag file"),
                      status_code=422)
    name = upload.filename
    data = await upload.read()
    limits = bags.UnpackLimits(max_unpacked_bytes=settings.bag_max_unpacked_bytes,
                               max_members=settings.bag_max_members)

    def work() -> bags.BagImport:
        trial_id = _trial_id(database, session_id, number)
        return bags.import_upload(database=database, trial_id=trial_id, filename=name,
                                  data=data, actor=actor(user), limits=limits)

    try:
        done = await anyio.to_thread.run_sync(work)
    except StudyAppError as exc:
        if exc.status_code == 404:
            raise HTTPException(status_code=404, detail=exc.message) from exc
        page = replace(base, filename=name, error=exc.message,
                       bag_trial=int(number) if number.isdigit() else None)
        return render(request, page, status_code=exc.status_code)
    return render(request, replace(base, bag_trial=int(number), filename=name, run=done.run,
                                   warnings=done.warnings))
