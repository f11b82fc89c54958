"""The robot link, app side: robot settings, runs through the agent, outcomes, metrics.

- Robot settings per study (shared by its versions): agent URL and bearer token. The token is
  stored so it can be sent; :func:`settings_public` never includes it.
- The agent's HTTP API: :mod:`studyapp.services.agent_client` (``AgentClient``,
  ``AgentError``, ``LinkConfig``, ``check_connection``).
- :func:`start_trial_run`: sends a trial (its block's planner and scenario, its
  ``start_positions``) as a ``RunRequest``; the trial goes ``running`` through
  :func:`studyapp.services.sessions.mark_trial` and a :class:`RobotRun` row records the attempt
  (1, 2, ... per trial: a re-run of an interrupted or aborted trial is a new attempt, both
  kept).
- :func:`finish_run`: a terminal event (or the app losing the agent) settles the run and
  fills the trial's status/outcome through ``mark_trial``, as the manual path does:
  :data:`TRIAL_RESULT`. :func:`correct_outcome` changes it with a reason (audited there).
- :func:`run_metrics`: :func:`analysis.path_metrics.path_metrics` of a stored run: duration
  (driving and paused apart), path length, minimum distance to the true people (simulator)
  and to the tracked people, planner step time from the log.
"""

from __future__ import annotations

import contextlib
import re
import time
from dataclasses import dataclass
from typing import Any

import httpx
from sqlalchemy import func
from sqlmodel import Session, col, select

from analysis.path_metrics import path_metrics
from studyapp.core.db import Database
from studyapp.errors import Conflict, Invalid, NotFound
from studyapp.models import Block, Trial, TrialOutcome, TrialStatus, TrialUpdate, utcnow
from studyapp.models.robot import (
    LIVE_STATES,
    TERMINAL_EVENTS,
    TOKEN_PATTERN,
    RobotRun,
    RobotSettings,
    RobotSettingsPublic,
    RobotSettingsUpdate,
    RunPublic,
    RunState,
    TrialMetrics,
)
from studyapp.services import audit, telemetry
from studyapp.services import sessions as sessions_svc
from studyapp.services.agent_client import AgentClient, AgentError, LinkConfig
from studyapp.services.common import get_or_404
from studyapp.services.studies import get_study

#: how a finished run fills the trial (status, outcome); notes get the error of a failure
TRIAL_RESULT: dict[RunState, tuple[TrialStatus, TrialOutcome]] = {
    RunState.goal: (TrialStatus.completed, TrialOutcome.reached_goal),
    RunState.collision: (TrialStatus.completed, TrialOutcome.collision),
    RunState.timeout: (TrialStatus.completed, TrialOutcome.timeout),
    RunState.stopped: (TrialStatus.aborted, TrialOutcome.intervention),
    RunState.aborted: (TrialStatus.aborted, TrialOutcome.intervention),
    RunState.failed: (TrialStatus.aborted, TrialOutcome.other),
    RunState.left_field: (TrialStatus.aborted, TrialOutcome.other),
    RunState.stuck: (TrialStatus.completed, TrialOutcome.timeout),
    RunState.interrupted: (TrialStatus.interrupted, TrialOutcome.other),
}
#: trial statuses from which "start trial" may send it (again)
STARTABLE = (TrialStatus.scheduled, TrialStatus.interrupted, TrialStatus.aborted)
#: the agent's live run states (``GET /status``)
LIVE_AGENT = ("running", "paused")
#: how much longer than ``start_timeout_s`` a start that got no answer waits for the agent's
#: run to appear, to stop it (it would block the robot, paused, until its paused timeout)
ORPHAN_WAIT_S = 10.0
ROBOT_ACTOR = "robot:agent"


# --------------------------------------------------------------------------- settings
def get_settings(*, session: Session, study_id: int) -> RobotSettings | None:
    """The robot of the study (any version), or None when none is configured."""
    study = get_study(session=session, study_id=study_id)
    return session.exec(select(RobotSettings).where(RobotSettings.study_key == study.key)).first()


def read_settings(*, session: Session, study_id: int) -> RobotSettings:
    """The study's robot settings to read (``GET``): :class:`NotFound` (404) while the study
    has none, as for any missing resource."""
    row = get_settings(session=session, study_id=study_id)
    if row is None:
        raise NotFound(f"study {study_id} has no robot configured yet (PUT its agent_url and "
                       "token first)")
    return row


def require_settings(*, session: Session, study_id: int) -> RobotSettings:
    """The study's robot settings for an operation that needs them (check, start, e-stop
    reset): 422 naming ``agent_url`` while the study has none (configure it first)."""
    row = get_settings(session=session, study_id=study_id)
    if row is None:
        raise Invalid("configure the study's robot (agent URL and token) first",
                      field="agent_url")
    return row


def settings_public(row: RobotSettings) -> RobotSettingsPublic:
    return RobotSettingsPublic(study_key=row.study_key, agent_url=row.agent_url,
                               has_token=bool(row.token), updated_at=row.updated_at)


def set_settings(*, session: Session, study_id: int, data: RobotSettingsUpdate,
                 actor: str) -> RobotSettings:
    """Create or change the study's robot settings (audited; the token logged as ``***``)."""
    url = data.agent_url.strip().rstrip("/")
    if not url.startswith(("http://", "https://")):
        raise Invalid("must start with http:// or https://", field="agent_url")
    try:  # a URL the agent client cannot build (bad port, host, control character) is a 422
        httpx.URL(url)
    except httpx.InvalidURL as exc:
        raise Invalid(f"not a usable URL: {exc}", field="agent_url") from exc
    study = get_study(session=session, study_id=study_id)
    row = session.exec(select(RobotSettings).where(RobotSettings.study_key == study.key)).first()
    if data.token is not None and not re.fullmatch(TOKEN_PATTERN, data.token):
        raise Invalid("printable ASCII only (the token is sent as an HTTP header)", field="token")
    token = (data.token or "").strip()
    if row is None and not token:
        raise Invalid("the robot's bearer token is required", field="token")
    if row is None:
        row = RobotSettings(study_key=study.key, agent_url=url, token=token, updated_at=utcnow())
        session.add(row)
        session.flush()
        audit.append(session=session, actor=actor, entity="robot_settings", entity_id=row.id,
                     field="*",
                     new={"study_key": study.key, "agent_url": url, "token": "***"})
    else:
        if url != row.agent_url:
            audit.append(session=session, actor=actor, entity="robot_settings", entity_id=row.id,
                         field="agent_url", old=row.agent_url, new=url)
            row.agent_url = url
        if token and token != row.token:
            audit.append(session=session, actor=actor, entity="robot_settings", entity_id=row.id,
                         field="token", old="***", new="***")
            row.token = token
        row.updated_at = utcnow()
        session.add(row)
    session.commit()
    return row


# --------------------------------------------------------------------------- runs
def get_run(*, session: Session, run_pk: int) -> RobotRun:
    return get_or_404(session, RobotRun, run_pk, "run")


def run_public(run: RobotRun) -> RunPublic:
    return RunPublic.model_validate(run)


def trial_runs(*, session: Session, trial_id: int) -> list[RobotRun]:
    return list(session.exec(select(RobotRun).where(RobotRun.trial_id == trial_id)
                        .order_by(col(RobotRun.attempt))))


def session_runs(*, session: Session, session_id: int) -> list[RobotRun]:
    """Every run of the session's trials (trial seq, then attempt)."""
    return list(session.exec(
        select(RobotRun).join(Trial, col(Trial.id) == col(RobotRun.trial_id))
        .where(Trial.session_id == session_id).order_by(col(Trial.seq), col(RobotRun.attempt))))


def live_run(*, session: Session, session_id: int) -> RobotRun | None:
    """The session's run still going (starting/running/paused), if any."""
    for run in session_runs(session=session, session_id=session_id):
        if run.state in LIVE_STATES:
            return run
    return None


def next_trial(*, session: Session, session_id: int) -> Trial | None:
    """The first trial in session order that "start trial" would send: an interrupted or
    robot-aborted one first comes back (re-run), else the next scheduled one."""
    trials = list(session.exec(select(Trial).where(Trial.session_id == session_id)
                          .order_by(col(Trial.seq))))
    for t in trials:
        if t.status is TrialStatus.interrupted:
            return t
    return next((t for t in trials if t.status is TrialStatus.scheduled), None)


def run_request(*, trial: Trial, block: Block, telemetry_url: str, seed: int,
                time_limit_s: float = 60.0) -> dict[str, Any]:
    """The agent's ``RunRequest`` body for ``trial`` (planner = the block's condition;
    ``perception`` left to the agent: the planner's own, LiDAR for edge-mpc)."""
    return {"trial_id": trial.id, "planner": block.condition, "scenario": block.scenario,
            "start_positions": list(trial.start_positions), "params": {}, "seed": seed,
            "time_limit_s": time_limit_s, "telemetry_url": telemetry_url}


def next_run_attempt(*, session: Session, trial_id: int) -> int:
    """The attempt number of the trial's next robot run (1, 2, ...; every run is kept), for a
    run started through the agent and for a bag attached afterwards alike."""
    return 1 + int(session.exec(select(func.count()).select_from(RobotRun)
                                .where(RobotRun.trial_id == trial_id)).one())


@dataclass(frozen=True)
class StartPlan:
    """A start that passed every app-side rule (:func:`plan_start`): what goes to the agent
    and what the run row will say."""

    trial_id: int
    study_key: str
    planner: str
    attempt: int
    body: dict[str, Any]
    agent_url: str
    token: str


def plan_start(*, session: Session, trial_id: int, telemetry_url: str) -> StartPlan:
    """Every rule the app applies to starting ``trial_id`` on the robot, checked without
    writing: the trial is startable (:data:`STARTABLE`), its session has no live run, the
    rules of ``mark_trial`` for trial -> running hold
    (:func:`studyapp.services.sessions.check_trial_move`: the session open, no other trial of
    it marked running, e.g. by hand on the run sheet), the study's robot is configured.
    409 (422 ``agent_url`` for the settings) otherwise."""
    trial = sessions_svc.get_trial(session=session, trial_id=trial_id)
    if trial.status not in STARTABLE:
        raise Conflict(f"trial {trial_id} is {trial.status.value}; only a scheduled, "
                       "interrupted or aborted trial can be started")
    live = live_run(session=session, session_id=trial.session_id)
    if live is not None:
        raise Conflict(f"run {live.run_id} (trial {live.trial_id}) is still live")
    study_session = sessions_svc.check_trial_move(session=session, trial=trial,
                                                  status=TrialStatus.running)
    study = get_study(session=session, study_id=study_session.study_id)
    row = require_settings(session=session, study_id=study.id or 0)
    block = get_or_404(session, Block, trial.block_id, "block")
    attempt = next_run_attempt(session=session, trial_id=trial_id)
    seed = study.get_protocol().seed * 1000 + trial.seq * 10 + attempt
    return StartPlan(trial_id=trial_id, study_key=study.key, planner=block.condition,
                     attempt=attempt, agent_url=row.agent_url, token=row.token,
                     body=run_request(trial=trial, block=block, telemetry_url=telemetry_url,
                                      seed=seed))


def _record_start(*, session: Session, trial_id: int, telemetry_url: str, run_id: str,
                  stand_in: str | None, actor: str) -> RobotRun:
    """The run row, its audit and trial -> running (one commit), the rules checked again
    under the write lock."""
    plan = plan_start(session=session, trial_id=trial_id, telemetry_url=telemetry_url)
    run = RobotRun(run_id=run_id, study_key=plan.study_key, trial_id=trial_id,
                   attempt=plan.attempt, planner=plan.planner, planner_stand_in=stand_in,
                   state=RunState.running, started_at=utcnow())
    session.add(run)
    session.flush()
    audit.append(session=session, actor=actor, entity="robot_run", entity_id=run.id, field="*",
                 new={"run_id": run_id, "trial_id": trial_id, "attempt": plan.attempt,
                      "planner": plan.planner, "stand_in": stand_in})
    sessions_svc.mark_trial(session=session, trial_id=trial_id, actor=actor,
                            data=TrialUpdate(status=TrialStatus.running,
                                             reason=f"robot run {run_id} attempt {plan.attempt}"))
    return run


def _stop_orphan(agent: AgentClient, run_id: str | None, trial_id: int,
                 wait_s: float) -> None:
    """Stop the agent's run ``run_id`` that the app could not record (best effort: a run the
    agent no longer has is fine). With ``run_id`` None (``POST /runs`` got no answer in
    time), the agent's current run is stopped once it shows up as this trial's, for up to
    ``wait_s`` while the agent still builds the planner (no run yet, then one whose stop
    answers 404 until it has started)."""
    deadline = time.monotonic() + wait_s
    with contextlib.suppress(AgentError):
        while time.monotonic() < deadline:
            target = run_id
            if target is None:
                run = agent.call("GET", "/status").get("run") or {}
                if run and (run.get("trial_id") != trial_id
                            or run.get("state") not in LIVE_AGENT):
                    return  # another trial's run, or it ended
                target = str(run["run_id"]) if run else None
            if target is not None:
                try:
                    agent.call("POST", f"/runs/{target}/stop")
                    return
                except AgentError as exc:
                    if run_id is not None or exc.agent_status != 404:
                        return
            time.sleep(0.2)


def start_trial_run(*, database: Database, trial_id: int, telemetry_url: str, actor: str,
                    config: LinkConfig, transport: httpx.BaseTransport | None = None,
                    ) -> RobotRun:
    """Send ``trial`` to the study's agent and record the attempt.

    1. The app's rules (:func:`plan_start`): when one fails, the agent is never asked.
    2. ``POST /runs``, outside any transaction (the agent builds and warms up the planner
       before it answers: seconds in which the app's other writes go on). The agent's refusal
       is :class:`AgentError` (its 4xx passed on: 409 run live / e-stop latched, 422 naming
       the field; 502 unreachable) and leaves the database unchanged.
    3. The run row, its audit and trial -> running in one commit, the rules checked again
       under the write lock. If anything fails after the agent accepted (a rule broken in the
       meantime, e.g. a trial marked running by hand, a database error), the agent's run is
       stopped (``POST /runs/{id}/stop``) and the error raised: the robot never drives a run
       the console does not show.
    """
    with database.read() as s:
        plan = plan_start(session=s, trial_id=trial_id, telemetry_url=telemetry_url)
    with AgentClient(plan.agent_url, plan.token, timeout_s=config.start_timeout_s,
                     transport=transport) as agent:
        run_id: str | None = None
        try:
            run_id = str(agent.call("POST", "/runs", plan.body)["run_id"])
            try:
                status = agent.call("GET", f"/runs/{run_id}")
            except AgentError:
                status = {}
            stand_in = status.get("planner_stand_in")
            with database.write() as s:
                return _record_start(session=s, trial_id=trial_id, telemetry_url=telemetry_url,
                                     run_id=run_id, stand_in=str(stand_in) if stand_in else None,
                                     actor=actor)
        except AgentError as exc:
            if run_id is not None or exc.unreachable:  # no answer: it may have started anyway
                _stop_orphan(agent, run_id, trial_id, config.start_timeout_s + ORPHAN_WAIT_S)
            raise
        except BaseException:
            _stop_orphan(agent, run_id, trial_id, config.start_timeout_s)
            raise


def manual_start_allowed(*, session: Session, trial_id: int) -> None:
    """With a robot configured, a trial starts only through it (one start path: a trial
    marked running by hand would have no run, and the robot page would skip it): 409."""
    trial = sessions_svc.get_trial(session=session, trial_id=trial_id)
    study_id = sessions_svc.get_session(session=session, session_id=trial.session_id).study_id
    if get_settings(session=session, study_id=study_id) is not None:
        raise Conflict("this study has a robot: start the trial on the session's robot page "
                       "(it sends the trial to the robot)")


def finish_run(*, session: Session, run_pk: int, state: RunState, error: str | None = None,
               actor: str = ROBOT_ACTOR) -> RobotRun:
    """Settle a run (``state`` terminal) and fill its trial's status/outcome via
    ``mark_trial``; commits (with anything the caller added before, e.g. the batch). A run
    already settled, or a trial already marked by hand, keeps what it has."""
    run = get_run(session=session, run_pk=run_pk)
    if run.state not in LIVE_STATES:
        session.commit()
        return run
    run.state = state
    run.outcome = state.value
    run.error = error
    run.ended_at = utcnow()
    session.add(run)
    status, outcome = TRIAL_RESULT[state]
    trial = sessions_svc.get_trial(session=session, trial_id=run.trial_id)
    notes = None
    if state is RunState.failed and error:
        notes = (trial.notes + "; " if trial.notes else "") + f"failed: {error}"[:500]
    if trial.status is TrialStatus.running:
        try:
            sessions_svc.mark_trial(session=session, trial_id=trial.id or 0, actor=actor,
                                    data=TrialUpdate(
                status=status, outcome=outcome, notes=notes,
                reason=f"robot run {run.run_id}: {state.value}"))
            return run
        except Conflict:
            pass
    session.commit()
    return run


def settle_from_batch(*, session: Session, result: telemetry.IngestResult) -> None:
    """After :func:`telemetry.ingest_batch` with a terminal event: settle the run (commits)."""
    if result.terminal is None:
        return
    state = TERMINAL_EVENTS[result.terminal]
    # the agent's reason with every end but the goal (a failure, a paused run timed out, ...)
    finish_run(session=session, run_pk=result.run_pk, state=state,
               error=(result.terminal_detail or None) if state is not RunState.goal else None)


def correct_outcome(*, session: Session, trial_id: int, outcome: str, reason: str,
                    actor: str) -> Trial:
    """The experimenter's correction of a trial's outcome (reason required; audited by
    ``mark_trial``)."""
    if not reason.strip():
        raise Invalid("say why the outcome changes (it is audited)", field="reason")
    try:
        value = TrialOutcome(outcome)
    except ValueError as exc:
        raise Invalid(f"one of {', '.join(o.value for o in TrialOutcome)}",
                      field="outcome") from exc
    trial = sessions_svc.get_trial(session=session, trial_id=trial_id)
    return sessions_svc.mark_trial(session=session, trial_id=trial_id, actor=actor,
                                   data=TrialUpdate(
        status=trial.status, outcome=value, reason=reason))


# --------------------------------------------------------------------------- metrics
def run_metrics(*, session: Session, run_pk: int) -> TrialMetrics:
    """:func:`analysis.path_metrics.path_metrics` of the run's stored samples and events."""
    get_run(session=session, run_pk=run_pk)
    df = telemetry.samples_frame(session=session, run_pk=run_pk)
    events = [(e.t_s, e.kind) for e in telemetry.run_events(session=session, run_pk=run_pk)]
    m = path_metrics(t_s=df["t_s"].to_numpy(float), xy_m=df[["x_m", "y_m"]].to_numpy(float),
                     people=list(df["people"]), people_truth=list(df["people_truth"]),
                     step_ms=df["step_ms"].astype(float).to_numpy(float), events=events)
    return TrialMetrics(run_pk=run_pk, n_samples=len(df), **m)  # type: ignore[arg-type]
