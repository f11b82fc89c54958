"""Recorded planner inputs: observation sequences to replay through planners for timing.

A recording drives a robot straight from a trial's start to its goal at 1.75 m/s through the
replayed crowd (it ignores everyone and never stops for a collision, so every recording has
the same length whatever a planner would have done) and keeps what a planner would have seen
at each 0.1 s step: the pedestrians present (perfect perception) or a simulated 2D scan of
them (LiDAR: :func:`planners.sim.lidar.simulate_scan`, 1,440 rays, +-0.05 m noise, with the
per-point velocities of the pedestrians hit). Replaying the same recording through several
planners times them on identical inputs.

Scenes: ``eth``, ``zara1``, ``univ`` when the ETH/UCY data is present, else the synthetic
scene (:mod:`planners.sim.synthetic`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from planners.paths import dataset_root
from planners.types import BenchmarkTrial, Observation, Trajectories

DATA_SCENES: tuple[str, ...] = ("eth", "zara1", "univ")
SYNTHETIC_SCENES: tuple[str, ...] = ("synthetic",)


@dataclass(frozen=True, eq=False)
class RecordedTrial:
    """One trial's observations, in step order.

    Attributes
    ----------
    scene, perception : where it was recorded (``perfect`` or ``lidar``).
    trial_id : the trial it follows.
    goal_m : (2,) the goal (for ``Planner.reset``).
    dt_s : step (0.1 s).
    observations : what a planner sees at each step.
    """

    scene: str
    perception: str
    trial_id: int
    goal_m: np.ndarray
    dt_s: float
    observations: tuple[Observation, ...]


def default_scenes(root: str | None = None) -> tuple[str, ...]:
    """``eth``, ``zara1``, ``univ`` when the dataset is present, else ``synthetic``."""
    return DATA_SCENES if dataset_root(root) is not None else SYNTHETIC_SCENES


def record_trial(
    traj: Trajectories,
    trial: BenchmarkTrial,
    perception: str,
    *,
    rng: np.random.Generator,
    max_steps: int = 60,
    v_max_mps: float = 1.75,
) -> RecordedTrial:
    """Observations of a robot driving straight to the goal through the replayed crowd.

    Parameters
    ----------
    traj : the scene's tracks (10 Hz).
    trial : start, goal, start frame.
    perception : ``perfect`` or ``lidar``.
    rng : LiDAR noise.
    max_steps : at most this many steps (fewer when the goal is reached).
    v_max_mps : robot speed.
    """
    from planners.sim.lidar import simulate_scan

    if perception not in ("perfect", "lidar"):
        raise ValueError(f"perception must be perfect or lidar, not {perception!r}")
    dt = float(traj.dt_s)
    start = np.asarray(trial.start_m, float)
    goal = np.asarray(trial.goal_m, float)
    delta = goal - start
    dist = float(np.hypot(*delta))
    direction = delta / dist if dist > 0 else np.zeros(2)
    heading = float(np.arctan2(delta[1], delta[0]))
    vel = direction * v_max_mps
    observations: list[Observation] = []
    for step in range(max_steps):
        travelled = min(dist, step * dt * v_max_mps)
        robot = start + direction * travelled
        if dist - travelled <= 1.0:
            break
        ids, pos, pvel = traj.at(int(trial.start_frame) + step)
        common: dict[str, Any] = dict(
            t_s=step * dt, dt_s=dt, robot_pos_m=robot, robot_vel_mps=vel,
            robot_heading_rad=heading, goal_m=goal, scene=traj.scene,
        )
        if perception == "perfect":
            obs = Observation(**common, ped_ids=np.asarray(ids, np.int64),
                              ped_pos_m=np.asarray(pos, float), ped_vel_mps=np.asarray(pvel, float))
        else:
            pts, hit = simulate_scan(robot, np.asarray(pos, float), rng=rng)
            obs = Observation(**common, scan_m=pts, scan_vel_mps=np.asarray(pvel, float)[hit])
        observations.append(obs)
    return RecordedTrial(traj.scene, perception, int(trial.trial_id), goal, dt, tuple(observations))


def record_scene(
    scene: str,
    perception: str,
    *,
    n_trials: int = 3,
    max_steps: int = 60,
    root: str | None = None,
    seed: int = 0,
    trial_ids: Sequence[int] | None = None,
) -> list[RecordedTrial]:
    """Recordings of ``n_trials`` trials spread evenly over the scene's trial list, or of the
    trials ``trial_ids`` of the scene (rows of the G-MPC list; ids of other scenes are ignored).

    Parameters
    ----------
    scene : ``eth`` ... ``univ`` or ``synthetic``.
    perception : ``perfect`` or ``lidar``.
    n_trials, max_steps : how many trials, and steps per trial at most.
    root : dataset root (default :func:`planners.paths.dataset_root`).
    seed : LiDAR noise and synthetic-scene seed.
    trial_ids : record these trials instead (``n_trials`` is then ignored).
    """
    from planners.sim.datasets import load_scene
    from planners.sim.trials import trials_for

    traj = load_scene(scene, root, seed=seed)
    trials = trials_for(scene, root=root, seed=seed)
    if trial_ids is not None:
        wanted = {int(i) for i in trial_ids}
        trials = [t for t in trials if int(t.trial_id) in wanted]
        picks = np.arange(len(trials))
    elif not trials:
        return []
    else:
        picks = np.unique(np.linspace(0, len(trials) - 1, max(1, n_trials)).round().astype(int))
    rng = np.random.default_rng(seed)
    return [
        record_trial(traj, trials[i], perception, rng=rng, max_steps=max_steps) for i in picks
    ]
