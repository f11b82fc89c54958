"""The robot link while runs are live (app side, docs/robot-link.md): the run actions, the
heartbeats, the reconciliation with the agent, the e-stop reset, the robot's state.

A run the agent no longer knows (it restarted: ``GET /runs/{id}`` answers 404, or the
heartbeat answer says ``"known": false``) cannot go on and cannot be stopped: the app settles
it ``interrupted`` (:func:`settle_unknown`) wherever it learns it, so a session never waits
for it:

- the heartbeat task (:class:`Heartbeats`): it starts by asking ``GET /runs/{id}``, reads
  ``run.known`` in every heartbeat answer (an agent that answers without ``"run"`` says
  nothing either way), and asks ``GET /runs/{id}`` again when the agent answers after a
  silence (a restart faster than ``agent_lost_after_s``);
- app start-up: :meth:`Heartbeats.resume_live` starts the task of every live run (so the
  reconciliation and the heartbeats resume without anyone opening the live view);
- stop, e-stop and resume (:func:`run_action`): a 404 from the agent for a live run;
- by hand: :func:`interrupt_run` ("Mark run interrupted", reason required, audited).
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from typing import Any

import httpx
from sqlmodel import Session, select

from studyapp.core.db import Database
from studyapp.errors import Conflict, Invalid
from studyapp.models.robot import LIVE_STATES, ConnectionCheck, RobotRun, RobotSettings, RunState
from studyapp.services import audit
from studyapp.services.agent_client import (
    AgentClient,
    AgentError,
    LinkConfig,
    agent_failure,
    agent_summary,
)
from studyapp.services.robot import finish_run, get_run, require_settings

#: the longest the robot page waits for the agent's state (a robot that is off must not
#: hold the page)
STATUS_TIMEOUT_S = 1.5


def unknown_reason(run_id: str) -> str:
    """The error of a run the agent no longer knows."""
    return f"the agent no longer knows run {run_id} (restarted?)"


def heartbeat_verdict(answer: object) -> bool | None:
    """Whether the agent knows the run, from its ``POST /heartbeat`` answer: ``run.known``
    (True/False); None when the answer says nothing (an agent that answers ``{"ok": true}``
    only, ``"run": null``, or anything unexpected)."""
    if not isinstance(answer, dict):
        return None
    run = answer.get("run")
    known = run.get("known") if isinstance(run, dict) else None
    return known if isinstance(known, bool) else None


def mark_interrupted(*, session: Session, run_pk: int, why: str) -> RobotRun:
    """The run ends ``interrupted`` with its data so far (the app lost the agent, or the agent
    lost the run); a run already settled keeps what it has."""
    run = get_run(session=session, run_pk=run_pk)
    if run.state not in LIVE_STATES:
        return run
    return finish_run(session=session, run_pk=run_pk, state=RunState.interrupted, error=why)


def settle_unknown(*, database: Database, run_pk: int) -> RobotRun:
    """The agent does not know the run (any more): ``interrupted``, :func:`unknown_reason`."""
    with database.write() as s:
        run = get_run(session=s, run_pk=run_pk)
        return mark_interrupted(session=s, run_pk=run_pk, why=unknown_reason(run.run_id))


def _settings_of(session: Session, run: RobotRun) -> RobotSettings:
    row = session.exec(
        select(RobotSettings).where(RobotSettings.study_key == run.study_key)).first()
    if row is None:
        raise Invalid("the study has no robot settings", field="agent_url")
    return row


# --------------------------------------------------------------------------- run actions
def _agent_call(agent: AgentClient, run: RobotRun, action: str) -> dict[str, Any]:
    if action == "estop":  # latched on the agent whatever it runs
        answer = agent.call("POST", "/estop")
        if run.state in LIVE_STATES:
            try:
                agent.call("GET", f"/runs/{run.run_id}")
            except AgentError as exc:
                if exc.agent_status == 404:  # the e-stop met no run: the agent lost it
                    raise
        return answer
    return agent.call("POST", f"/runs/{run.run_id}/{action}")


def run_action(*, database: Database, run_pk: int, action: str,
               config: LinkConfig) -> dict[str, Any]:
    """``stop`` (``POST /runs/{id}/stop``), ``estop`` (``POST /estop``, latched there until
    reset) or ``resume`` (``POST /runs/{id}/resume``, a run paused by a lost link) at the
    run's agent; the outcome then comes with the agent's events. A live run the agent answers
    404 for (it restarted) is settled ``interrupted`` at once, and the answer says so
    (``{"run_id", "state": "interrupted", "error"}``); any other refusal is
    :class:`AgentError`."""
    if action not in ACTIONS:
        raise Invalid(f"one of {', '.join(ACTIONS)}", field="action")
    with database.read() as s:
        run = get_run(session=s, run_pk=run_pk)
        row = _settings_of(s, run)
    with AgentClient(row.agent_url, row.token, timeout_s=config.request_timeout_s) as agent:
        try:
            return _agent_call(agent, run, action)
        except AgentError as exc:
            if exc.status_code != 404 or run.state not in LIVE_STATES:
                raise
    settled = settle_unknown(database=database, run_pk=run_pk)
    return {"run_id": settled.run_id, "state": settled.state.value, "error": settled.error}


#: the run actions of the console and the JSON API
ACTIONS = ("stop", "estop", "resume")


def interrupt_run(*, database: Database, run_pk: int, reason: str, actor: str,
                  config: LinkConfig) -> RobotRun:
    """The experimenter's "Mark run interrupted": a live run ends ``interrupted`` now (its
    trial ``interrupted``, so it can be run again), audited with ``reason`` (422 ``reason``
    when empty; 409 if the run is not live). Then the agent is asked to stop the run, in case
    it still drives it (best effort: an agent that restarted or is off has nothing to stop);
    its stop event no longer changes the settled run."""
    if not reason.strip():
        raise Invalid("say why the run counts as interrupted (it is audited)", field="reason")
    with database.write() as s:
        run = get_run(session=s, run_pk=run_pk)
        if run.state not in LIVE_STATES:
            raise Conflict(f"run {run.run_id} is {run.state.value}; only a live run can be "
                           "marked interrupted")
        row = _settings_of(s, run)
        audit.append(session=s, actor=actor, entity="robot_run", entity_id=run.id,
                     field="state", old=run.state.value, new=RunState.interrupted.value,
                     reason=reason.strip())
        run = finish_run(session=s, run_pk=run_pk, state=RunState.interrupted, actor=actor,
                         error=f"marked interrupted by hand: {reason.strip()}"[:2000])
    with AgentClient(row.agent_url, row.token, timeout_s=config.request_timeout_s) as agent, \
            contextlib.suppress(AgentError):
        agent.call("POST", f"/runs/{run.run_id}/stop")
    return run


# --------------------------------------------------------------------------- the robot
def agent_state(*, row: RobotSettings, config: LinkConfig) -> ConnectionCheck:
    """The robot as the robot page shows it: ``GET /status`` of the study's agent (at most
    :data:`STATUS_TIMEOUT_S`; its checked fields only, :func:`agent_summary`); ``ok`` False
    with the reason while it does not answer as an agent."""
    timeout_s = min(config.request_timeout_s, STATUS_TIMEOUT_S)
    with AgentClient(row.agent_url, row.token, timeout_s=timeout_s) as agent:
        try:
            status = agent_summary("status", agent.call("GET", "/status"))
        except AgentError as exc:
            return ConnectionCheck(ok=False, error=agent_failure(exc, "GET", "/status"))
    if status is None:
        return ConnectionCheck(ok=False, error="GET /status: not a planner agent's answer")
    return ConnectionCheck(ok=True, status=status)


def estop_reset(*, database: Database, study_id: int, actor: str, config: LinkConfig,
                reason: str = "") -> dict[str, Any]:
    """Unlatch the e-stop of the study's agent (``POST /estop/reset``), audited on the
    study's robot settings (field ``estop``: what the agent said before -> ``reset``). The
    agent's refusal is :class:`AgentError` (502 unreachable)."""
    with database.read() as s:
        row = require_settings(session=s, study_id=study_id)
    with AgentClient(row.agent_url, row.token, timeout_s=config.request_timeout_s) as agent:
        before: object = None
        with contextlib.suppress(AgentError):
            before = agent.call("GET", "/status").get("estop")
        answer = agent.call("POST", "/estop/reset")
    with database.write() as s:
        audit.append(session=s, actor=actor, entity="robot_settings", entity_id=row.id,
                     field="estop", old="latched" if before is True else before, new="reset",
                     reason=reason.strip() or "e-stop reset from the console")
        s.commit()
    return answer


# --------------------------------------------------------------------------- heartbeat
async def _known(client: httpx.AsyncClient, run_id: str) -> bool | None:
    """``GET /runs/{id}``: False on 404 (the agent does not know the run), True on 2xx, None
    when it cannot tell (no answer, another status)."""
    try:
        r = await client.get(f"/runs/{run_id}")
    except httpx.HTTPError:
        return None
    return False if r.status_code == 404 else True if r.status_code < 300 else None


def _json(r: httpx.Response) -> object:
    try:
        return r.json()
    except ValueError:
        return None


class Heartbeats:
    """Heartbeat tasks on the app's event loop, one per live run: first the reconciliation
    (``GET /runs/{id}``), then ``POST /heartbeat`` with ``{"t_s", "run_id"}`` every
    ``heartbeat_interval_s``; the task ends when the run is no longer live. The run ends
    ``interrupted`` when no heartbeat got through for ``agent_lost_after_s`` (the agent is
    unreachable) or when the agent does not know it (see the module docstring)."""

    def __init__(self, database: Database, config: LinkConfig) -> None:
        self.database = database
        self.config = config
        self._tasks: dict[int, asyncio.Task[None]] = {}

    def ensure(self, run_pk: int) -> None:
        """Start the run's heartbeat task unless it is running (call on the event loop)."""
        task = self._tasks.get(run_pk)
        if task is None or task.done():
            self._tasks[run_pk] = asyncio.get_running_loop().create_task(self._beat(run_pk))

    def resume_live(self) -> list[int]:
        """At app start-up: the task of every live run the agent drives (those settle or go
        on as the agent says); the runs' pks."""
        with self.database.read() as s:
            pks = [r.id or 0 for r in s.exec(select(RobotRun).where(
                RobotRun.source == "agent", RobotRun.state.in_(LIVE_STATES)))]  # type: ignore[attr-defined]
        for pk in pks:
            self.ensure(pk)
        return pks

    def running(self) -> list[int]:
        return [pk for pk, t in self._tasks.items() if not t.done()]

    async def stop_all(self) -> None:
        """Cancel every task (app shut-down)."""
        tasks = [t for t in self._tasks.values() if not t.done()]
        for t in tasks:
            t.cancel()
        for t in tasks:
            with contextlib.suppress(asyncio.CancelledError):
                await t

    def _live(self, run_pk: int) -> bool:
        with self.database.read() as s:
            return get_run(session=s, run_pk=run_pk).state in LIVE_STATES

    async def _interrupt(self, run_pk: int, why: str) -> None:
        async with self.database.write_async() as s:
            mark_interrupted(session=s, run_pk=run_pk, why=why)

    async def _beat(self, run_pk: int) -> None:
        with self.database.read() as s:
            run = get_run(session=s, run_pk=run_pk)
            row = s.exec(select(RobotSettings)
                         .where(RobotSettings.study_key == run.study_key)).first()
        if row is None:
            return
        cfg, unknown = self.config, unknown_reason(run.run_id)
        async with httpx.AsyncClient(base_url=row.agent_url, timeout=cfg.request_timeout_s,
                                     headers={"Authorization": f"Bearer {row.token}"}) as c:
            first = await _known(c, run.run_id)  # e.g. at app start-up after a restart
            if first is False:
                await self._interrupt(run_pk, unknown)
                return
            last_ok, silent = time.monotonic(), first is None
            while self._live(run_pk):
                try:
                    r = await c.post("/heartbeat", json={"t_s": time.time(),
                                                         "run_id": run.run_id})
                    ok = r.status_code < 300
                except httpx.HTTPError:
                    ok = False
                if ok:
                    known = heartbeat_verdict(_json(r))
                    if known is None and silent:  # back after a silence: the same agent?
                        known = await _known(c, run.run_id)
                    if known is False:
                        await self._interrupt(run_pk, unknown)
                        return
                    last_ok, silent = time.monotonic(), False
                else:
                    silent = True
                if time.monotonic() - last_ok > cfg.agent_lost_after_s:
                    await self._interrupt(run_pk, f"agent at {row.agent_url} unreachable for "
                                                  f"{cfg.agent_lost_after_s:g} s")
                    return
                await asyncio.sleep(cfg.heartbeat_interval_s)
