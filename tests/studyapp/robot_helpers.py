"""Helpers of the robot-link tests: a study robot, a run row, telemetry batches."""

from __future__ import annotations

import math
from typing import Any

from sqlmodel import Session

from studyapp.models import TrialStatus, TrialUpdate, utcnow
from studyapp.models.robot import RobotRun, RobotSettingsUpdate, RunState
from studyapp.services import robot, sessions
from tests.factories import ACTOR, Seeded

TOKEN = "robot-token-0123"


def add_robot(session: Session, seeded: Seeded, *, url: str = "http://127.0.0.1:9",
              token: str = TOKEN) -> None:
    robot.set_settings(session=session, study_id=seeded.study.id or 0,
                       data=RobotSettingsUpdate(agent_url=url, token=token), actor=ACTOR)


def add_run(session: Session, seeded: Seeded, *, run_id: str = "run-a", trial_index: int = 0,
            study_key: str | None = None) -> RobotRun:
    """A live run of the session's ``trial_index``-th trial (the trial marked running), as
    :func:`robot.start_trial_run` leaves it once the agent answered."""
    detail = sessions.session_detail(session=session, session_id=seeded.session.id or 0)
    trial = sorted((t for b in detail.blocks for t in b.trials), key=lambda t: t.seq)[trial_index]
    run = RobotRun(run_id=run_id, study_key=study_key or seeded.study.key, trial_id=trial.id,
                   attempt=1, planner="edge-mpc", state=RunState.running, started_at=utcnow())
    session.add(run)
    session.flush()
    sessions.mark_trial(session=session, trial_id=trial.id, actor=ACTOR,
                        data=TrialUpdate(status=TrialStatus.running))
    return run


def sample(k: int, *, x0: float = 1.0, v: float = 0.5, scan: bool = False) -> dict[str, Any]:
    """Step ``k`` of a robot driving +x at ``v`` m/s from (x0, 4.5), 10 Hz."""
    x = x0 + v * 0.1 * k
    return {"k": k, "t_s": round(0.1 * k, 6), "pose": [x, 4.5, 0.0], "vel": [v, 0.0],
            "cmd": [v, 0.0], "cmd_kind": "unicycle", "step_ms": 4.0 + k % 3,
            "groups": [[[5.0, 6.0], [6.0, 6.0], [6.0, 7.0], [5.0, 7.0]]],
            "people": [[1, 5.5, 6.5, 0.0, 0.0], [2, 5.5, 7.5, 0.1, math.pi / 10]],
            "scan": [[x + 2.0, 4.5], [x, 6.5]] if scan else None}


def batch(run_id: str, seq: int, *, per: int = 5, events: list[dict[str, Any]] | None = None,
          scan: bool = False) -> dict[str, Any]:
    return {"run_id": run_id, "seq": seq,
            "samples": [sample(seq * per + i, scan=scan) for i in range(per)],
            "events": events or []}
