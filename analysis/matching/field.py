"""The field part of the matching simulation: one :class:`FieldUnit` per planner x scenario x
assignment of the groups x seed, each run through the field robot's own agent code into one
:class:`FieldRun` record."""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from analysis.bench.jobs import job_seed
from analysis.matching.config import MatchingConfig

_LOCAL_URL = "http://127.0.0.1/simulated"  # batches stay in the local spool (no sender)


# --------------------------------------------------------------------------- field part
@dataclass(frozen=True)
class FieldUnit:
    """One simulated field run: planner, scenario, assignment of the groups (``rotation``: its
    index in :meth:`MatchingConfig.scenario_assignments`, ``positions``: the assignment), seed
    index; ``camera``: the sim robot's camera tracker is on (:attr:`MatchingConfig.camera`);
    ``params``: the run's planner overrides, sorted by name (:attr:`MatchingConfig.params`)."""

    planner: str
    scenario: str
    rotation: int
    seed_index: int
    seed: int
    positions: tuple[int, ...]
    camera: bool = False
    params: tuple[tuple[str, Any], ...] = ()

    @property
    def key(self) -> str:
        parts: list[Any] = [self.planner, self.scenario, list(self.positions), self.seed]
        if self.camera:  # runs without the camera keep the keys they always had
            parts.append("camera")
        if self.params:
            parts.append([list(kv) for kv in self.params])
        text = json.dumps(parts)
        return "field-" + hashlib.sha256(text.encode()).hexdigest()[:20]


@dataclass(frozen=True)
class FieldRun:
    """The record of one simulated field run (one row of ``field/trials.parquet``).

    ``outcome`` is the agent's end state (``goal``, ``collision``, ``timeout``, ``failed``);
    distances in metres, times in seconds, ``step_ms_*`` in milliseconds;
    ``min_dist_true_people_m`` is to the simulator's people (ground truth, as the benchmark's
    MinD), ``min_dist_tracked_people_m`` to the people the planner was given (NaN when no
    person was tracked).
    """

    job_key: str
    planner: str
    runs_as: str
    scenario: str
    rotation: int
    positions: str
    seed_index: int
    seed: int
    outcome: str
    success: bool
    collision: bool
    timeout: bool
    error: str
    n_samples: int
    duration_s: float
    path_length_m: float
    min_dist_true_people_m: float
    min_dist_tracked_people_m: float
    step_ms_mean: float
    step_ms_p95: float
    time_limit_s: float

    def as_row(self) -> dict[str, Any]:
        return asdict(self)


def field_units(config: MatchingConfig) -> list[FieldUnit]:
    """Every field run of ``config``, planner by planner, one per scenario x assignment x seed
    (the seed does not depend on the planner: each sees the same people)."""
    units = []
    params = tuple(sorted((config.params or {}).items()))
    for planner in config.planners:
        for scenario in config.field_scenarios:
            for r, positions in enumerate(config.scenario_assignments(scenario)):
                for s in range(config.seeds):
                    seed = job_seed(config.base_seed, f"field-{scenario}", r * 1000 + s)
                    units.append(FieldUnit(planner, scenario, r, s, seed, positions,
                                           camera=config.camera, params=params))
    return units


def _nan(v: float | None) -> float:
    return math.nan if v is None else float(v)


def run_field_unit(unit: FieldUnit, *, spool_path: Path, time_limit_s: float) -> FieldRun:
    """Run one simulated field run through the agent's own code and summarise it."""
    from analysis.path_metrics import path_metrics
    from planners.agent.app import RunRequest, start_run_from_request
    from planners.agent.backends.sim import SimBackend, SimRobotConfig
    from planners.agent.runner import Agent
    from planners.agent.settings import AgentSettings
    from planners.agent.spool import TelemetrySpool

    # no heartbeat watchdog and no step deadline (the sim steps as fast as the planner
    # allows, whatever the machine's load), one telemetry batch per run
    # (the other settings: the agent's defaults and its CROWDNAV_AGENT_* environment)
    settings = AgentSettings.model_validate(dict(
        token="simulation", spool_path=spool_path, realtime=False, heartbeat_timeout_s=1e9,
        step_deadline_ms=1e9, telemetry_batch_s=1e6))
    spool = TelemetrySpool(spool_path)
    from planners.camera import FIELD_CAMERA

    backend = SimBackend(SimRobotConfig(camera=FIELD_CAMERA if unit.camera else None))
    agent = Agent(settings, backend, spool=spool)
    try:
        run_id = start_run_from_request(agent, RunRequest(
            planner=unit.planner, scenario=unit.scenario,  # type: ignore[arg-type]
            start_positions=list(unit.positions), seed=unit.seed, time_limit_s=time_limit_s,
            telemetry_url=_LOCAL_URL, params=dict(unit.params)))
        agent.wait()
        status = agent.run_status(run_id)
        samples = [s for b in spool.batches(run_id) for s in json.loads(b.body)["samples"]]
        spool.delete_through(run_id, 1 << 62)
    finally:
        agent.shutdown()
        spool.close()
    t = np.array([s["t_s"] for s in samples], float)
    xy = np.array([s["pose"][:2] for s in samples], float).reshape(-1, 2)
    step = np.array([np.nan if s["step_ms"] is None else s["step_ms"] for s in samples], float)
    m = path_metrics(t_s=t, xy_m=xy, people=[s["people"] for s in samples], step_ms=step,
                     people_truth=[s.get("people_truth") for s in samples])
    state = str(status["state"])
    return FieldRun(
        job_key=unit.key, planner=unit.planner,
        runs_as=unit.planner, scenario=unit.scenario,
        rotation=unit.rotation, positions=",".join(map(str, unit.positions)),
        seed_index=unit.seed_index, seed=unit.seed, outcome=state, success=state == "goal",
        collision=state == "collision", timeout=state == "timeout",
        error=str(status.get("error") or ""), n_samples=len(samples),
        duration_s=_nan(m["duration_s"]), path_length_m=_nan(m["path_length_m"]),
        min_dist_true_people_m=_nan(m["min_dist_true_people_m"]),
        min_dist_tracked_people_m=_nan(m["min_dist_tracked_people_m"]),
        step_ms_mean=_nan(m["step_ms_mean"]),
        step_ms_p95=_nan(m["step_ms_p95"]), time_limit_s=float(time_limit_s),
    )
