"""``crowdnav speed``: simulator steps/s (no planner) and LiDAR scans/s.

Example::

    crowdnav speed                      # synthetic scene, 4 settings, LiDAR with 30 pedestrians
    crowdnav speed --scene zara1 --steps 500 --repeats 7 --out out/speed.csv

Simulator: for each of offline/online x perfect/lidar, ``--steps`` env steps with a fixed
action (``zero``: the robot stands at the start; ``straight``: full speed straight at the goal,
resetting the trial whenever it ends), on the first trial of the scene's generated trial list.
LiDAR: :func:`planners.sim.lidar.simulate_scan` for 30 pedestrians placed uniformly at random
(fixed seed) in a 16 m x 16 m square around the scanner, at least 1 m from it, with noise, against
the goal of 1,000 scans per CPU second. Its speed against the loop-over-rays test oracle (in
``tests/sim/scan_oracle.py``, which no product module imports) is measured beside the tests:
``python -m tests.benchmarks.lidar_speed`` prints both medians and their ratio.
Perception: scan -> entities -> groups -> pentagons per control step
(:func:`analysis.benchmarks.perception.scan_to_pentagons`, ``--peds`` pedestrians, ``--steps``
steps; the median step).
Every figure is the median over ``--repeats`` timed runs (after one warm-up run); the load
average is printed because other processes on the machine slow the figures down.
"""

from __future__ import annotations

import os
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from analysis.errors import AnalysisError
from planners.sim.env import CrowdEnv, SimConfig
from planners.types import MODES, PERCEPTIONS, Action, BenchmarkTrial, HolonomicAction, Trajectories

ACTIONS: tuple[str, ...] = ("zero", "straight")


@dataclass(frozen=True)
class SpeedConfig:
    """One ``crowdnav speed`` run (flags of the same names; see the module docstring).

    scene, trials : the scene and the trial list its first trial comes from; steps : env steps
    per timed run; action : ``zero`` or ``straight``; scans : LiDAR scans per timed run;
    peds : pedestrians around the scanner;
    repeats : timed runs per figure (the median is reported); skip_sim : only the LiDAR part;
    out : also write the rows to this CSV.
    """

    scene: str = "synthetic"
    trials: str = "generated"
    steps: int = 300
    action: str = "straight"
    scans: int = 500
    peds: int = 30
    repeats: int = 5
    seed: int = 0
    skip_sim: bool = False
    out: str | None = None

    def __post_init__(self) -> None:
        for name in ("steps", "scans", "peds", "repeats"):
            if getattr(self, name) < 1:
                raise AnalysisError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.action not in ACTIONS:
            known = ", ".join(ACTIONS)
            raise AnalysisError(f"action must be one of {known}, not {self.action!r}")


@dataclass(frozen=True)
class SpeedRow:
    """One measured figure.

    ``what`` (e.g. ``sim offline/lidar``); ``per_s``: median count per wall-clock second;
    ``per_cpu_s``: median count per second of this process's CPU time (less sensitive to other
    processes on a shared machine; everything measured here runs on one thread).
    """

    what: str
    per_s: float
    per_cpu_s: float
    unit: str
    repeats: int
    note: str = ""


def median_rate(fn: Callable[[], int], repeats: int) -> tuple[float, float]:
    """Medians over ``repeats`` of ``count / wall s`` and ``count / CPU s``; ``fn()`` counts."""
    fn()  # warm-up
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        n = fn()
        wall.append(n / max(time.perf_counter() - t0, 1e-12))
        cpu.append(n / max(time.process_time() - c0, 1e-12))
    return statistics.median(wall), statistics.median(cpu)


def _straight(env: CrowdEnv) -> Action:
    delta = env.goal_m - env.robot_pos_m
    v = delta / max(float(np.hypot(*delta)), 1e-9) * env.config.v_max_mps
    return HolonomicAction(v[0], v[1])


def sim_steps_rate(
    traj: Trajectories, trial: BenchmarkTrial, config: SimConfig, *, steps: int, action: str,
    seed: int,
    repeats: int,
) -> tuple[float, float]:
    """Median env steps per wall and per CPU second over ``repeats`` runs of ``steps`` steps."""
    env = CrowdEnv(traj, config)

    def run() -> int:
        env.reset(seed=seed, options={"trial": trial})
        act = _straight(env) if action == "straight" else HolonomicAction(0.0, 0.0)
        for _ in range(steps):
            _, _, term, trunc, _ = env.step(act)
            if term or trunc:
                env.reset(seed=seed, options={"trial": trial})
        return steps

    return median_rate(run, repeats)


def lidar_layout(n_peds: int, seed: int, half_width_m: float = 8.0) -> np.ndarray:
    """(n_peds, 2) random centres in a square around the origin, >= 1 m from it."""
    rng = np.random.default_rng(seed)
    out = np.zeros((0, 2))
    while out.shape[0] < n_peds:
        p = rng.uniform(-half_width_m, half_width_m, size=(n_peds, 2))
        out = np.vstack([out, p[np.hypot(p[:, 0], p[:, 1]) >= 1.0]])
    return out[:n_peds]


def lidar_rate(n_peds: int, scans: int, seed: int, repeats: int) -> tuple[float, float]:
    """Median (wall, CPU) scans/s of simulate_scan on :func:`lidar_layout`."""
    from planners.sim.lidar import simulate_scan

    peds = lidar_layout(n_peds, seed)
    robot = np.zeros(2)

    def run() -> int:
        rng = np.random.default_rng(seed)
        for _ in range(scans):
            simulate_scan(robot, peds, rng=rng)
        return scans

    return median_rate(run, repeats)


def _first_trial(scene: str, source: str) -> BenchmarkTrial:
    from planners.sim.trials import trials_for

    trials = trials_for(scene, source)
    if not trials:
        raise AnalysisError(f"no {source} trials for scene {scene!r}")
    return trials[0]


def run(config: SpeedConfig) -> int:
    """Measure and print the figures of ``config`` (and write them to ``config.out``)."""
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    print(f"machine: {os.cpu_count()} cores, load average {load[0]:.2f} {load[1]:.2f} "
          f"{load[2]:.2f} (other processes slow these figures down)")
    rows: list[SpeedRow] = []
    if not config.skip_sim:
        from planners.sim.datasets import load_scene

        traj = load_scene(config.scene, seed=config.seed)
        trial = _first_trial(config.scene, config.trials)
        print(f"simulator: scene {config.scene}, trial {trial.trial_id} ({trial.task}), "
              f"{config.steps} steps x {config.repeats} runs, action {config.action}")
        for mode in MODES:
            for perception in PERCEPTIONS:
                cfg = SimConfig(mode=mode, perception=perception)
                wall, cpu = sim_steps_rate(traj, trial, cfg, steps=config.steps,
                                           action=config.action, seed=config.seed,
                                           repeats=config.repeats)
                rows.append(SpeedRow(f"sim {mode}/{perception}", wall, cpu, "steps/s",
                                     config.repeats, f"scene {config.scene}"))
    fast = lidar_rate(config.peds, config.scans, config.seed, config.repeats)
    rows.append(SpeedRow("lidar simulate_scan", *fast, "scans/s", config.repeats,
                         f"{config.peds} peds, 1440 rays"))
    from analysis.benchmarks.perception import scan_to_pentagons

    per = scan_to_pentagons(config.peds, config.steps, seed=config.seed)
    rows.append(SpeedRow("perception scan->pentagons", per["hz"], 1.0 / per["cpu_median_s"],
                         "steps/s", 1, f"{config.peds} peds, median of {config.steps} steps, "
                         f"{per['points']:.0f} points, {per['groups']:.1f} groups"))

    width = max(len(r.what) for r in rows)
    print(f"{'':<{width}}  {'per wall s':>11} {'per CPU s':>11}")
    for r in rows:
        print(f"{r.what:<{width}}  {r.per_s:>11.1f} {r.per_cpu_s:>11.1f} {r.unit:<8} {r.note}")
    goal = "meets" if fast[1] >= 1000 else "misses"
    print(f"LiDAR goal >= 1000 scans/s on one core: {goal} "
          f"({fast[0]:.0f} per wall s, {fast[1]:.0f} per CPU s)")
    if config.out:
        import pandas as pd

        path = Path(config.out)
        path.parent.mkdir(parents=True, exist_ok=True)
        pd.DataFrame([r.__dict__ for r in rows]).to_csv(path, index=False)
        print(f"wrote {path}")
    return 0
