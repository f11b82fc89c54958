"""Robot console (HTML): the study's robot settings and "test connection", a session's robot
page (start the next trial, runs, metrics, outcome correction, re-run), the live view (SSE)
and the replay page. Each route calls the robot service (:mod:`studyapp.services.robot`)."""

from __future__ import annotations

import asyncio
import json
from collections.abc import AsyncIterator
from dataclasses import dataclass, field
from typing import ClassVar

import anyio.to_thread
from fastapi import APIRouter, HTTPException, Request
from fastapi.responses import HTMLResponse, RedirectResponse, Response, StreamingResponse
from sqlmodel import Session

from studyapp.api.routes.robot import link_of, telemetry_url
from studyapp.core.security import csrf_token
from studyapp.errors import StudyAppError
from studyapp.models import TrialOutcome
from studyapp.models.robot import LIVE_STATES, RobotRun, RobotSettingsUpdate
from studyapp.services import robot as svc
from studyapp.services import sessions as sessions_svc
from studyapp.services import telemetry
from studyapp.services.studies import get_study
from studyapp.web.deps import CheckedForm, CurrentUser, CurrentWriter, DatabaseDep, actor
from studyapp.web.forms import text
from studyapp.web.pages import ConsoleContext
from studyapp.web.render import render

router = APIRouter()
FIELD_M = (10.0, 9.0)
#: the robot's goal drawn on the field: the agent's field default (``planners.agent.field``),
#: which every run gets since ``svc.run_request`` sends no goal
GOAL_M = (9.0, 4.5)
STREAM_PERIOD_S = 0.1


@dataclass(frozen=True, kw_only=True)
class RunRow:
    """One run on a robot page; ``planner_note`` says when a stand-in ran instead."""

    id: int
    run_id: str
    trial_id: int
    trial_seq: int
    attempt: int
    planner: str
    planner_note: str
    state: str
    outcome: str | None
    error: str | None
    n_samples: int
    live: bool
    metrics: dict[str, float | None] | None


def _run_row(session: Session, run: RobotRun, seq: int, with_metrics: bool = True) -> RunRow:
    m = svc.run_metrics(session=session, run_pk=run.id or 0).model_dump() if with_metrics \
        and run.n_samples else None
    return RunRow(id=run.id or 0, run_id=run.run_id, trial_id=run.trial_id, trial_seq=seq,
                  attempt=run.attempt, planner=run.planner,
                  planner_note=f"stand-in: {run.planner_stand_in}" if run.planner_stand_in
                  else "", state=run.state.value, outcome=run.outcome, error=run.error,
                  n_samples=run.n_samples, live=run.state in LIVE_STATES, metrics=m)


@dataclass(frozen=True, kw_only=True)
class RobotSettingsPage(ConsoleContext):
    """``console/robot_settings.html``: agent URL, whether a token is stored (never the
    token), the last connection check."""

    template: ClassVar[str] = "console/robot_settings.html"
    study_id: int
    study_name: str
    agent_url: str
    has_token: bool
    check: dict[str, object] | None = None
    errors: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True, kw_only=True)
class RobotSessionPage(ConsoleContext):
    """``console/robot_session.html``: the next trial to send, the live run (if any), every
    run of the session with its metrics, correction and re-run forms."""

    template: ClassVar[str] = "console/robot_session.html"
    study_id: int
    session_id: int
    configured: bool
    next_trial: dict[str, object] | None
    live: RunRow | None
    runs: list[RunRow]
    outcomes: list[str]
    error: str | None = None


@dataclass(frozen=True, kw_only=True)
class LivePage(ConsoleContext):
    """``console/live.html``: the field, robot, path, group spaces and people over SSE
    (``stream_url``), stop and e-stop always visible while the run is live."""

    template: ClassVar[str] = "console/live.html"
    run: RunRow
    session_id: int
    stream_url: str
    field_m: tuple[float, float] = FIELD_M
    goal_m: tuple[float, float] = GOAL_M


@dataclass(frozen=True, kw_only=True)
class ReplayPage(ConsoleContext):
    """``console/replay.html``: a finished run animated with a time slider (``log_url``)."""

    template: ClassVar[str] = "console/replay.html"
    run: RunRow
    session_id: int
    log_url: str
    field_m: tuple[float, float] = FIELD_M
    goal_m: tuple[float, float] = GOAL_M


def _http(exc: StudyAppError) -> HTTPException:
    return HTTPException(status_code=exc.status_code, detail=exc.message)


def _see_other(url: str) -> RedirectResponse:
    return RedirectResponse(url, status_code=303)


# --------------------------------------------------------------------------- settings
def _settings_page(request: Request, user: str, database: DatabaseDep, study_id: int, **kw: object,
                   ) -> RobotSettingsPage:
    with database.read() as s:
        try:
            study = get_study(session=s, study_id=study_id)
            row = svc.get_settings(session=s, study_id=study_id)
        except StudyAppError as exc:
            raise _http(exc) from exc
    return RobotSettingsPage(user=user, csrf_token=csrf_token(request), study_id=study_id,
                             study_name=study.name, agent_url=row.agent_url if row else "",
                             has_token=bool(row and row.token), **kw)  # type: ignore[arg-type]


@router.get("/console/studies/{study_id}/robot", response_class=HTMLResponse)
def robot_settings(request: Request, study_id: int, user: CurrentUser,
                   database: DatabaseDep) -> HTMLResponse:
    return render(request, _settings_page(request, user.username, database, study_id))


@router.post("/console/studies/{study_id}/robot", response_class=HTMLResponse)
def robot_settings_save(request: Request, study_id: int, user: CurrentWriter, database: DatabaseDep,
                        form: CheckedForm) -> Response:
    try:
        data = RobotSettingsUpdate(agent_url=text(form, "agent_url") or "-",
                                   token=text(form, "token") or None)
        with database.write() as s:
            svc.set_settings(session=s, study_id=study_id, data=data, actor=actor(user))
    except StudyAppError as exc:
        field_name = getattr(exc, "field", "agent_url")
        page = _settings_page(request, user.username, database, study_id,
                              errors={field_name: getattr(exc, "reason", exc.message)})
        return render(request, page, status_code=exc.status_code)
    return _see_other(f"/console/studies/{study_id}/robot")


@router.post("/console/studies/{study_id}/robot/check", response_class=HTMLResponse)
def robot_check(request: Request, study_id: int, user: CurrentWriter, database: DatabaseDep,
                form: CheckedForm) -> HTMLResponse:
    with database.read() as s:
        row = svc.get_settings(session=s, study_id=study_id)
    if row is None:
        page = _settings_page(request, user.username, database, study_id,
                              errors={"agent_url": "save the robot settings first"})
        return render(request, page, status_code=422)
    check = svc.check_connection(row=row, config=link_of(request.app)[0])
    return render(request, _settings_page(request, user.username, database, study_id,
                                          check=check.model_dump()))


# --------------------------------------------------------------------------- session
def _session_page(request: Request, user: str, database: DatabaseDep, session_id: int,
                  error: str | None = None) -> RobotSessionPage:
    with database.read() as s:
        try:
            session = sessions_svc.get_session(session=s, session_id=session_id)
            detail = sessions_svc.session_detail(session=s, session_id=session_id)
        except StudyAppError as exc:
            raise _http(exc) from exc
        seqs = {t.id: t.seq for b in detail.blocks for t in b.trials}
        blocks = {t.id: b for b in detail.blocks for t in b.trials}
        runs = [_run_row(s, r, seqs.get(r.trial_id, -1))
                for r in svc.session_runs(session=s, session_id=session_id)]
        nxt = svc.next_trial(session=s, session_id=session_id)
        configured = svc.get_settings(session=s, study_id=session.study_id) is not None
    next_view: dict[str, object] | None = None
    if nxt is not None and nxt.id is not None:  # a stored trial always has its id
        b = blocks[nxt.id]
        next_view = {"id": nxt.id, "seq": nxt.seq, "scenario": b.scenario,
                     "planner": b.condition, "code": b.code, "status": nxt.status.value,
                     "start_positions": list(nxt.start_positions)}
    live = next((r for r in runs if r.live), None)
    return RobotSessionPage(user=user, csrf_token=csrf_token(request),
                            study_id=session.study_id, session_id=session_id,
                            configured=configured, next_trial=next_view, live=live, runs=runs,
                            outcomes=[o.value for o in TrialOutcome], error=error)


@router.get("/console/sessions/{session_id}/robot", response_class=HTMLResponse)
def robot_session(request: Request, session_id: int, user: CurrentUser,
                  database: DatabaseDep) -> HTMLResponse:
    return render(request, _session_page(request, user.username, database, session_id))


@router.post("/console/trials/{trial_id}/robot/start", response_class=HTMLResponse)
async def robot_start(request: Request, trial_id: int, user: CurrentWriter, database: DatabaseDep,
                      form: CheckedForm) -> Response:
    """Send the trial to the agent (the next one, or a re-run) and open the live view."""
    config, beats = link_of(request.app)

    def work() -> RobotRun:
        with database.write() as s:
            return svc.start_trial_run(session=s, trial_id=trial_id, config=config,
                                       telemetry_url=telemetry_url(request), actor=actor(user))

    try:
        run = await anyio.to_thread.run_sync(work)
    except StudyAppError as exc:
        with database.read() as s:
            sid = sessions_svc.get_trial(session=s, trial_id=trial_id).session_id
        message, code = exc.message, exc.status_code
        page = await anyio.to_thread.run_sync(
            lambda: _session_page(request, user.username, database, sid, error=message))
        return render(request, page, status_code=code)
    beats.ensure(run.id or 0)
    return _see_other(f"/console/runs/{run.id}/live")


@router.post("/console/trials/{trial_id}/robot/outcome")
def robot_outcome(request: Request, trial_id: int, user: CurrentWriter, database: DatabaseDep,
                  form: CheckedForm) -> Response:
    """Correct a trial's outcome with a reason (audited)."""
    try:
        with database.write() as s:
            t = svc.correct_outcome(session=s, trial_id=trial_id, outcome=text(form, "outcome"),
                                    reason=text(form, "reason"), actor=actor(user))
    except StudyAppError as exc:
        raise _http(exc) from exc
    return _see_other(f"/console/sessions/{t.session_id}/robot")


# --------------------------------------------------------------------------- live + replay
def _run_and_session(database: DatabaseDep, run_pk: int) -> tuple[RunRow, int]:
    with database.read() as s:
        try:
            run = svc.get_run(session=s, run_pk=run_pk)
            trial = sessions_svc.get_trial(session=s, trial_id=run.trial_id)
        except StudyAppError as exc:
            raise _http(exc) from exc
        return _run_row(s, run, trial.seq, with_metrics=run.state not in LIVE_STATES), \
            trial.session_id


@router.get("/console/runs/{run_pk}/live", response_class=HTMLResponse)
async def live_view(request: Request, run_pk: int, user: CurrentUser,
                    database: DatabaseDep) -> HTMLResponse:
    row, sid = await anyio.to_thread.run_sync(lambda: _run_and_session(database, run_pk))
    if row.live:
        link_of(request.app)[1].ensure(run_pk)  # e.g. after an app restart
    return render(request, LivePage(user=user.username, csrf_token=csrf_token(request),
                                    run=row, session_id=sid,
                                    stream_url=f"/console/runs/{run_pk}/stream"))


@router.post("/console/runs/{run_pk}/{action}")
async def live_action(request: Request, *, run_pk: int, action: str, user: CurrentWriter,
                      database: DatabaseDep, form: CheckedForm) -> Response:
    """Stop / e-stop / resume from the live view (a form post, or fetch from live.js)."""
    if action not in svc.ACTIONS:
        raise HTTPException(status_code=404, detail=f"no action {action}")
    config, beats = link_of(request.app)

    def work() -> dict[str, object]:
        with database.read() as s:
            return svc.ACTIONS[action](session=s, run_pk=run_pk, config=config)

    try:
        await anyio.to_thread.run_sync(work)
    except StudyAppError as exc:
        raise _http(exc) from exc
    if action == "resume":
        beats.ensure(run_pk)
    return _see_other(f"/console/runs/{run_pk}/live")


def _frame(database: DatabaseDep, run_pk: int, after_id: int) -> tuple[dict[str, object], int]:
    with database.read() as s:
        run = svc.get_run(session=s, run_pk=run_pk)
        df = telemetry.samples_frame(session=s, run_pk=run_pk, after_id=after_id)
    samples = [{"t": r.t_s, "x": r.x_m, "y": r.y_m, "h": r.heading_rad, "g": r.groups,
                "p": r.people, "ms": None if r.step_ms != r.step_ms else r.step_ms}
               for r in df.itertuples(index=False)]
    last = int(df["id"].max()) if len(df) else after_id
    return {"state": run.state.value, "outcome": run.outcome, "error": run.error,
            "live": run.state in LIVE_STATES, "n": run.n_samples, "samples": samples}, last


@router.get("/console/runs/{run_pk}/stream")
async def live_stream(request: Request, run_pk: int, user: CurrentUser,
                      database: DatabaseDep) -> StreamingResponse:
    """Server-sent events every 0.1 s: the samples since the last event and the run state;
    ends once the run is settled."""

    async def events() -> AsyncIterator[str]:
        last = 0
        while not await request.is_disconnected():
            frame, last = _frame(database, run_pk, last)
            yield f"data: {json.dumps(frame)}\n\n"
            if not frame["live"]:
                return
            await asyncio.sleep(STREAM_PERIOD_S)

    return StreamingResponse(events(), media_type="text/event-stream",
                             headers={"Cache-Control": "no-store"})


@router.get("/console/runs/{run_pk}/replay", response_class=HTMLResponse)
def replay_view(request: Request, run_pk: int, user: CurrentUser,
                database: DatabaseDep) -> HTMLResponse:
    row, sid = _run_and_session(database, run_pk)
    return render(request, ReplayPage(user=user.username, csrf_token=csrf_token(request),
                                      run=row, session_id=sid,
                                      log_url=f"/console/runs/{run_pk}/log.json"))


@router.get("/console/runs/{run_pk}/log.json")
def replay_log(run_pk: int, user: CurrentUser, database: DatabaseDep) -> Response:
    frame, _ = _frame(database, run_pk, 0)
    with database.read() as s:
        frame["events"] = [{"t": e.t_s, "kind": e.kind, "detail": e.detail}
                           for e in telemetry.run_events(session=s, run_pk=run_pk)]
    return Response(json.dumps(frame), media_type="application/json")
