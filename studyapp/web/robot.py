"""Robot console (HTML): the study's robot settings and "test connection", a session's robot
page (the robot's state and "Reset e-stop", start any startable trial, "Mark run
interrupted", runs, metrics, outcome correction, re-run), the live view (SSE) and the replay
page. Each route calls the robot services (:mod:`studyapp.services.robot`,
:mod:`studyapp.services.robot_link`)."""

from __future__ import annotations

import asyncio
import json
from collections.abc import AsyncIterator
from dataclasses import dataclass, field
from typing import Annotated, ClassVar

import anyio.to_thread
from fastapi import APIRouter, HTTPException, Query, Request
from fastapi.responses import HTMLResponse, RedirectResponse, Response, StreamingResponse
from sqlmodel import Session

from studyapp.api.routes.robot import link_of, telemetry_url
from studyapp.core.security import csrf_token
from studyapp.errors import FormError, StudyAppError
from studyapp.models import DbId, TrialOutcome, TrialStatus
from studyapp.models.robot import LIVE_STATES, RobotRun, RobotSettings
from studyapp.models.sessions import SessionDetail
from studyapp.services import robot as svc
from studyapp.services import robot_link, telemetry
from studyapp.services import sessions as sessions_svc
from studyapp.services.agent_client import check_connection
from studyapp.services.studies import get_study
from studyapp.web import blinding
from studyapp.web.deps import CheckedForm, CurrentUser, CurrentWriter, DatabaseDep, actor
from studyapp.web.forms import parse_robot_settings, text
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
    """One run on a robot page; ``planner_note`` says when a stand-in ran instead; ``code``
    the trial's blind code, ``positions`` who stands where (:mod:`studyapp.web.blinding`)."""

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
    code: str = ""
    positions: str = ""


def _run_row(session: Session, run: RobotRun, seq: int, with_metrics: bool = True) -> RunRow:
    m = svc.run_metrics(session=session, run_pk=run.id or 0).model_dump() if with_metrics \
        and run.n_samples else None
    label = blinding.trial_label(session=session, trial_id=run.trial_id)
    return RunRow(code=label.code, positions=label.positions,
                  id=run.id or 0, run_id=run.run_id, trial_id=run.trial_id, trial_seq=seq,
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
class RobotState:
    """The robot as the page shows it (``GET /status`` of the agent): ``online`` False while
    the agent does not answer (``error`` says why); its state and whether the e-stop is
    latched."""

    online: bool
    state: str | None = None
    estop: bool = False
    paused_reason: str | None = None
    error: str | None = None


@dataclass(frozen=True, kw_only=True)
class TrialRow:
    """One trial of the session on the robot page; ``start`` is what its button does
    ("start", "re-run") or None when it cannot be sent now (``note`` says why)."""

    id: int
    seq: int
    scenario: str
    code: str
    planner: str
    status: str
    start: str | None
    note: str = ""


@dataclass(frozen=True, kw_only=True)
class RobotSessionPage(ConsoleContext):
    """``console/robot_session.html``: the robot's state (offline, e-stop latched: "Reset
    e-stop"), the next trial to send, every trial with its start / re-run button, the live
    run (if any, with "Mark run interrupted"), every run of the session with its metrics,
    correction and re-run forms."""

    template: ClassVar[str] = "console/robot_session.html"
    blind: bool = True  # planners shown only as their codes (studyapp.web.blinding)
    study_id: int
    session_id: int
    configured: bool
    next_trial: dict[str, object] | None
    live: RunRow | None
    runs: list[RunRow]
    outcomes: list[str]
    trials: list[TrialRow] = field(default_factory=list)
    robot: RobotState | None = None
    error: str | None = None


@dataclass(frozen=True, kw_only=True)
class LivePage(ConsoleContext):
    """``console/live.html``: the field, robot, path, group spaces and people over SSE
    (``stream_url``), stop and e-stop always visible while the run is live."""

    template: ClassVar[str] = "console/live.html"
    blind: bool = True
    run: RunRow
    session_id: int
    stream_url: str
    field_m: tuple[float, float] = FIELD_M
    goal_m: tuple[float, float] = GOAL_M


@dataclass(frozen=True, kw_only=True)
class ReplayPage(ConsoleContext):
    """``console/replay.html``: a finished run animated with a time slider (``log_url``)."""

    template: ClassVar[str] = "console/replay.html"
    blind: bool = True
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
def robot_settings(request: Request, study_id: DbId, user: CurrentUser,
                   database: DatabaseDep) -> HTMLResponse:
    return render(request, _settings_page(request, user.username, database, study_id))


@router.post("/console/studies/{study_id}/robot", response_class=HTMLResponse)
def robot_settings_save(request: Request, study_id: DbId, user: CurrentWriter,
                        database: DatabaseDep, form: CheckedForm) -> Response:
    try:
        data = parse_robot_settings(form)
        with database.write() as s:
            svc.set_settings(session=s, study_id=study_id, data=data, actor=actor(user))
    except FormError as exc:
        page = _settings_page(request, user.username, database, study_id, errors=exc.errors)
        return render(request, page, status_code=exc.status_code)
    except StudyAppError as exc:
        field_name = getattr(exc, "field", "agent_url")
        page = _settings_page(request, user.username, database, study_id,
                              errors={field_name: getattr(exc, "reason", exc.message)})
        return render(request, page, status_code=exc.status_code)
    return _see_other(f"/console/studies/{study_id}/robot")


@router.post("/console/studies/{study_id}/robot/check", response_class=HTMLResponse)
def robot_check(request: Request, study_id: DbId, user: CurrentWriter, database: DatabaseDep,
                form: CheckedForm) -> HTMLResponse:
    with database.read() as s:
        row = svc.get_settings(session=s, study_id=study_id)
    if row is None:
        page = _settings_page(request, user.username, database, study_id,
                              errors={"agent_url": "save the robot settings first"})
        return render(request, page, status_code=422)
    check = check_connection(row=row, config=link_of(request.app)[0])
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
        labels = blinding.session_labels(session=s, session_id=session_id)
        settings_row = svc.get_settings(session=s, study_id=session.study_id)
    live_rows = [r for r in runs if r.live]
    robot = _robot_state(request, settings_row)
    trials = _trial_rows(detail, busy=bool(live_rows), open_session=detail.status in (
        "scheduled", "running"))
    next_view: dict[str, object] | None = None
    if nxt is not None and nxt.id is not None:  # a stored trial always has its id
        b = blocks[nxt.id]
        next_view = {"id": nxt.id, "seq": nxt.seq, "scenario": b.scenario,
                     "planner": b.condition, "code": b.code, "status": nxt.status.value,
                     "start_positions": list(nxt.start_positions),
                     "positions": labels[nxt.id].positions}
    return RobotSessionPage(user=user, csrf_token=csrf_token(request),
                            study_id=session.study_id, session_id=session_id,
                            configured=settings_row is not None, next_trial=next_view,
                            live=live_rows[0] if live_rows else None, runs=runs,
                            outcomes=[o.value for o in TrialOutcome], trials=trials,
                            robot=robot, error=error)


def _robot_state(request: Request, row: RobotSettings | None) -> RobotState | None:
    if row is None:
        return None
    check = robot_link.agent_state(row=row, config=link_of(request.app)[0])
    st = check.status or {}
    state, reason = st.get("state"), st.get("paused_reason")
    return RobotState(online=check.ok, state=str(state) if state else None,
                      estop=st.get("estop") is True,
                      paused_reason=str(reason) if reason else None, error=check.error)


def _trial_rows(detail: SessionDetail, *, busy: bool, open_session: bool) -> list[TrialRow]:
    """Every trial in session order with what its button does: start (scheduled) or re-run
    (interrupted, aborted) while no run is live and the session is open; a trial marked
    running without a robot run blocks the others until it is ended on the run sheet."""
    hand_running = any(t.status is TrialStatus.running for b in detail.blocks
                       for t in b.trials) and not busy
    rows = []
    for b in detail.blocks:
        for t in b.trials:
            start = {TrialStatus.scheduled: "start", TrialStatus.interrupted: "re-run",
                     TrialStatus.aborted: "re-run"}.get(t.status)
            note = ""
            if t.status is TrialStatus.running and not busy:
                note = "marked running without a robot run: end it on the run sheet"
            if not open_session or busy or hand_running:
                start = None
            rows.append(TrialRow(id=t.id, seq=t.seq, scenario=b.scenario, code=b.code,
                                 planner=b.condition, status=t.status.value, start=start,
                                 note=note))
    return sorted(rows, key=lambda r: r.seq)


@router.get("/console/sessions/{session_id}/robot", response_class=HTMLResponse)
def robot_session(request: Request, session_id: DbId, user: CurrentUser, database: DatabaseDep,
                  blind: Annotated[int, Query(ge=0, le=1)] = 1) -> HTMLResponse:
    """The session's robot page; ``blind`` as on the run sheet (1: planners as codes)."""
    page = _session_page(request, user.username, database, session_id)
    return render(request, blinding.blind_page(page, blind=bool(blind)))


@router.post("/console/trials/{trial_id}/robot/start", response_class=HTMLResponse)
async def robot_start(request: Request, trial_id: DbId, user: CurrentWriter, database: DatabaseDep,
                      form: CheckedForm) -> Response:
    """Send the trial to the agent (the next one, or a re-run) and open the live view."""
    config, beats = link_of(request.app)
    url = telemetry_url(request)

    def work() -> RobotRun:
        return svc.start_trial_run(database=database, trial_id=trial_id, config=config,
                                   telemetry_url=url, actor=actor(user))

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
def robot_outcome(request: Request, trial_id: DbId, user: CurrentWriter, database: DatabaseDep,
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
async def live_view(request: Request, run_pk: DbId, user: CurrentUser, database: DatabaseDep,
                    blind: Annotated[int, Query(ge=0, le=1)] = 1) -> HTMLResponse:
    row, sid = await anyio.to_thread.run_sync(lambda: _run_and_session(database, run_pk))
    if row.live:
        link_of(request.app)[1].ensure(run_pk)  # e.g. after an app restart
    page = LivePage(user=user.username, csrf_token=csrf_token(request), run=row, session_id=sid,
                    stream_url=f"/console/runs/{run_pk}/stream{'' if blind else '?blind=0'}")
    return render(request, blinding.blind_page(page, blind=bool(blind)))


@router.post("/console/runs/{run_pk}/interrupt")
async def run_interrupt(request: Request, run_pk: DbId, user: CurrentWriter,
                        database: DatabaseDep, form: CheckedForm) -> Response:
    """"Mark run interrupted" (the box ticked to confirm, a reason: audited); back to the
    session's robot page, where the trial can be run again."""
    if text(form, "confirm") != "yes":
        raise HTTPException(status_code=422,
                            detail="confirm: tick the box to mark the run interrupted")
    config = link_of(request.app)[0]

    def work() -> RobotRun:
        return robot_link.interrupt_run(database=database, run_pk=run_pk, config=config,
                                        reason=text(form, "reason"), actor=actor(user))

    try:
        run = await anyio.to_thread.run_sync(work)
    except StudyAppError as exc:
        raise _http(exc) from exc
    with database.read() as s:
        sid = sessions_svc.get_trial(session=s, trial_id=run.trial_id).session_id
    return _see_other(f"/console/sessions/{sid}/robot")


@router.post("/console/studies/{study_id}/robot/estop-reset")
async def estop_reset(request: Request, study_id: DbId, user: CurrentWriter,
                      database: DatabaseDep, form: CheckedForm) -> Response:
    """"Reset e-stop" (the box ticked to confirm; audited); back to the page it came from
    (``session_id``: that session's robot page, else the study's robot settings)."""
    if text(form, "confirm") != "yes":
        raise HTTPException(status_code=422,
                            detail="confirm: tick the box once the robot is safe to move")
    config = link_of(request.app)[0]
    try:
        await anyio.to_thread.run_sync(lambda: robot_link.estop_reset(
            database=database, study_id=study_id, actor=actor(user), config=config,
            reason=text(form, "reason")))
    except StudyAppError as exc:
        raise _http(exc) from exc
    sid = text(form, "session_id")
    return _see_other(f"/console/sessions/{int(sid)}/robot" if sid.isdigit()
                      else f"/console/studies/{study_id}/robot")


@router.post("/console/runs/{run_pk}/{action}")
async def live_action(request: Request, *, run_pk: DbId, action: str, user: CurrentWriter,
                      database: DatabaseDep, form: CheckedForm) -> Response:
    """Stop / e-stop / resume from the live view (a form post, or fetch from live.js)."""
    if action not in robot_link.ACTIONS:
        raise HTTPException(status_code=404, detail=f"no action {action}")
    config, beats = link_of(request.app)

    def work() -> dict[str, object]:
        return robot_link.run_action(database=database, run_pk=run_pk, action=action,
                                     config=config)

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
async def live_stream(request: Request, run_pk: DbId, user: CurrentUser, database: DatabaseDep,
                      blind: Annotated[int, Query(ge=0, le=1)] = 1) -> StreamingResponse:
    """Server-sent events every 0.1 s: the samples since the last event and the run state;
    ends once the run is settled (``blind``: planner names redacted from the texts)."""
    with database.read() as s:
        try:
            names, code = blinding.run_names(session=s, run_pk=run_pk)
        except StudyAppError as exc:
            raise _http(exc) from exc

    async def events() -> AsyncIterator[str]:
        last = 0
        while not await request.is_disconnected():
            frame, last = _frame(database, run_pk, last)
            if blind:
                frame = blinding.blind_frame(frame, names, code)
            yield f"data: {json.dumps(frame)}\n\n"
            if not frame["live"]:
                return
            await asyncio.sleep(STREAM_PERIOD_S)

    return StreamingResponse(events(), media_type="text/event-stream",
                             headers={"Cache-Control": "no-store"})


@router.get("/console/runs/{run_pk}/replay", response_class=HTMLResponse)
def replay_view(request: Request, run_pk: DbId, user: CurrentUser, database: DatabaseDep,
                blind: Annotated[int, Query(ge=0, le=1)] = 1) -> HTMLResponse:
    row, sid = _run_and_session(database, run_pk)
    page = ReplayPage(user=user.username, csrf_token=csrf_token(request), run=row,
                      session_id=sid,
                      log_url=f"/console/runs/{run_pk}/log.json{'' if blind else '?blind=0'}")
    return render(request, blinding.blind_page(page, blind=bool(blind)))


@router.get("/console/runs/{run_pk}/log.json")
def replay_log(run_pk: DbId, user: CurrentUser, database: DatabaseDep,
               blind: Annotated[int, Query(ge=0, le=1)] = 1) -> Response:
    frame, _ = _frame(database, run_pk, 0)
    with database.read() as s:
        frame["events"] = [{"t": e.t_s, "kind": e.kind, "detail": e.detail}
                           for e in telemetry.run_events(session=s, run_pk=run_pk)]
        if blind:
            frame = blinding.blind_frame(frame, *blinding.run_names(session=s, run_pk=run_pk))
    return Response(json.dumps(frame), media_type="application/json")
