"""The crowd-navigation simulator with the Gymnasium contract (no gym dependency).

``CrowdEnv(trajectories, config)`` runs one :class:`~planners.types.BenchmarkTrial` at a time::

    env = CrowdEnv(traj, SimConfig(mode="online", perception="lidar"))
    obs, info = env.reset(seed=0, options={"trial": trial})
    while True:
        obs, reward, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break

One step (``dt_s`` = one 10 Hz frame):

1. The action is clipped (holonomic: world velocity to ``|v| <= v_max``; unicycle: ``v`` to
   ``[-v_max, v_max]`` and ``omega`` to ``[-omega_max, omega_max]``, integrated exactly along
   the arc) and the robot moves.
2. The pedestrians advance one frame: *offline* they replay the recording from
   ``trial.start_frame``; *online* they are ORCA agents (:mod:`planners.sim.orca`) that see the
   robot's position at the start of the step and its mean velocity over the step.
3. Checks on the new state, in this order: collision (a robot-pedestrian centre distance
   ``< collision_dist_m``, ignoring pedestrians that appeared ``appear_grace_s`` ago or less:
   a pedestrian can collide once more than 10 frames have passed since its first frame, i.e.
   from 11 frames after it (1.1 s; the frame on which it appeared is 0 frames after), one frame
   later than our earlier rule and as the paper's code does (issue 13)), goal (distance to the
   goal ``<= goal_tol_m``), time-out (``trial.time_limit_steps`` steps taken). Collision and
   goal end the episode with ``terminated``; the time-out with ``truncated`` (Gymnasium's
   convention).

Collisions are checked at the end of each step only (the states a planner sees), as in the
reference benchmark.

``info`` holds ``outcome`` (:class:`~planners.types.Outcome`), ``min_dist_m`` (smallest centre
distance to a pedestrian that can collide, i.e. past its appearance grace; ``inf`` if none),
``min_dist_all_m`` (the same over every pedestrian present), ``t_s``, ``frame`` and
``n_peds``. The reward is the crowdattn-rl shaping of REFERENCE section 1.7 without its
discomfort terms: +10 on success, -20 on collision, else 2 x the progress towards the goal.

Randomness (LiDAR noise) comes only from a ``np.random.Generator`` seeded in :meth:`reset`:
the same trial and seed give the same episode.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from planners.errors import ConfigError, CrowdNavError
from planners.sim.lidar import LidarConfig, simulate_scan
from planners.sim.orca import OrcaConfig, OrcaCrowd, PedestrianTracks
from planners.types import (
    MODES,
    PERCEPTIONS,
    Action,
    BenchmarkTrial,
    HolonomicAction,
    Kinematics,
    Observation,
    Outcome,
    Trajectories,
)

__all__ = ["CrowdEnv", "SimConfig", "integrate_unicycle"]

REWARD_SUCCESS = 10.0
REWARD_COLLISION = -20.0
REWARD_PROGRESS = 2.0


@dataclass(frozen=True)
class SimConfig:
    """Simulator settings (the paper's defaults).

    Attributes
    ----------
    mode : ``offline`` (replay) or ``online`` (ORCA pedestrians).
    perception : ``perfect`` (pedestrian states) or ``lidar`` (scan points).
    kinematics : ``holonomic`` or ``unicycle``; actions must be of this kind.
    dt_s : step; must equal the trajectories' frame time.
    v_max_mps : robot speed limit.
    omega_max_radps : yaw-rate limit (unicycle only); 45 deg/s as on the paper's robot.
    collision_dist_m : robot-pedestrian centre distance below which they collide.
    goal_tol_m : the goal counts as reached within this distance.
    appear_grace_s : a pedestrian not older than this cannot collide (nor counts for
        min_dist_m); it can from ``grace_frames + 1`` frames after its first frame on.
    lidar : scanner settings.
    orca : ORCA settings (online mode; default :meth:`OrcaConfig.paper_code`, the paper's
        code's rule).
    """

    mode: Literal["offline", "online"] = "offline"
    perception: Literal["perfect", "lidar"] = "perfect"
    kinematics: Kinematics = "holonomic"
    dt_s: float = 0.1
    v_max_mps: float = 1.75
    omega_max_radps: float = math.pi / 4
    collision_dist_m: float = 0.5
    goal_tol_m: float = 1.0
    appear_grace_s: float = 1.0
    lidar: LidarConfig = field(default_factory=LidarConfig)
    orca: OrcaConfig = field(default_factory=OrcaConfig.paper_code)

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ConfigError(f"SimConfig.mode must be one of {MODES}, got {self.mode!r}")
        if self.perception not in PERCEPTIONS:
            raise ConfigError(
                f"SimConfig.perception must be one of {PERCEPTIONS}, got {self.perception!r}"
            )
        if self.kinematics not in ("holonomic", "unicycle"):
            raise ConfigError(
                f"SimConfig.kinematics must be 'holonomic' or 'unicycle', got {self.kinematics!r}"
            )
        for name in ("dt_s", "v_max_mps", "omega_max_radps", "collision_dist_m", "goal_tol_m"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"SimConfig.{name} must be > 0, got {getattr(self, name)}")
        if not self.appear_grace_s >= 0:
            raise ConfigError(f"SimConfig.appear_grace_s must be >= 0, got {self.appear_grace_s}")
        if not isinstance(self.lidar, LidarConfig) or not isinstance(self.orca, OrcaConfig):
            raise ConfigError("SimConfig.lidar / .orca must be LidarConfig / OrcaConfig")

    @property
    def grace_frames(self) -> int:
        """Appearance grace in whole steps (10 at 1 s and 0.1 s): a pedestrian can collide once
        more than this many frames have passed since its first frame."""
        return math.ceil(self.appear_grace_s / self.dt_s - 1e-9)


def integrate_unicycle(
    pos_m: np.ndarray, heading_rad: float, v_mps: float, omega_radps: float, dt_s: float
) -> tuple[np.ndarray, float]:
    """Exact unicycle motion over ``dt_s`` at constant ``(v, omega)``.

    Returns the new ``(2,)`` position and heading (wrapped to [-pi, pi)). Along the arc of
    radius ``v / omega``; a straight line when ``|omega * dt| < 1e-9``.
    """
    th1 = heading_rad + omega_radps * dt_s
    if abs(omega_radps * dt_s) < 1e-9:
        dx, dy = v_mps * dt_s * math.cos(heading_rad), v_mps * dt_s * math.sin(heading_rad)
    else:
        r = v_mps / omega_radps
        dx = r * (math.sin(th1) - math.sin(heading_rad))
        dy = -r * (math.cos(th1) - math.cos(heading_rad))
    new = np.asarray(pos_m, float) + np.array([dx, dy])
    return new, (th1 + math.pi) % (2 * math.pi) - math.pi


class CrowdEnv:
    """One scene's crowd, a robot and a trial at a time (see the module docstring).

    Parameters
    ----------
    trajectories : the scene's recorded tracks (10 Hz).
    config : simulator settings.
    """

    def __init__(self, trajectories: Trajectories, config: SimConfig = SimConfig()) -> None:
        if abs(trajectories.dt_s - config.dt_s) > 1e-9:
            raise ConfigError(
                f"trajectories of {trajectories.scene!r} have dt_s={trajectories.dt_s}, "
                f"the simulator steps {config.dt_s} s; resample them first"
            )
        self.trajectories = trajectories
        self.config = config
        self.tracks = PedestrianTracks.from_trajectories(trajectories)
        self._crowd = (
            OrcaCrowd(trajectories, config.orca, config.dt_s) if config.mode == "online" else None
        )
        self._rng = np.random.default_rng()
        self.trial: BenchmarkTrial | None = None
        self.steps = 0
        self.frame = 0
        self.outcome = Outcome.RUNNING
        self.robot_pos_m = np.zeros(2)
        self.robot_vel_mps = np.zeros(2)
        self.robot_heading_rad = 0.0
        self.goal_m = np.zeros(2)
        self.ped_ids = np.zeros(0, dtype=np.int64)
        self.ped_pos_m = np.zeros((0, 2))
        self.ped_vel_mps = np.zeros((0, 2))
        self.ped_first_frame = np.zeros(0, dtype=np.int64)

    # -- Gymnasium contract ----------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Observation, dict[str, Any]]:
        """Start ``options["trial"]``; ``seed`` seeds the LiDAR noise generator."""
        trial = (options or {}).get("trial")
        if not isinstance(trial, BenchmarkTrial):
            raise ConfigError('CrowdEnv.reset needs options={"trial": BenchmarkTrial}')
        if trial.scene != self.trajectories.scene:
            raise ConfigError(
                f"trial {trial.trial_id} is for scene {trial.scene!r}, "
                f"this env replays {self.trajectories.scene!r}"
            )
        if trial.time_limit_steps < 1:
            raise ConfigError(f"trial {trial.trial_id}: time_limit_steps must be >= 1")
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self.trial = trial
        self.steps = 0
        self.frame = int(trial.start_frame)
        self.outcome = Outcome.RUNNING
        self.robot_pos_m = np.array(trial.start_m, dtype=float)
        self.goal_m = np.array(trial.goal_m, dtype=float)
        self.robot_vel_mps = np.zeros(2)
        delta = self.goal_m - self.robot_pos_m
        self.robot_heading_rad = float(math.atan2(delta[1], delta[0]))
        if self._crowd is not None:
            self._crowd.reset(self.frame)
        self._load_peds()
        min_d, min_all, _ = self._distances()
        return self._observation(), self._info(min_d, min_all)

    def step(self, action: Action) -> tuple[Observation, float, bool, bool, dict[str, Any]]:
        """Apply ``action`` for one step; returns ``(obs, reward, terminated, truncated, info)``."""
        if self.trial is None or self.outcome is not Outcome.RUNNING:
            raise CrowdNavError("CrowdEnv.step called before reset() or after the episode ended")
        cfg = self.config
        if action.kind != cfg.kinematics:
            raise ConfigError(f"action kind {action.kind!r} but the robot is {cfg.kinematics!r}")
        old_pos = self.robot_pos_m
        old_goal_dist = float(np.hypot(*(self.goal_m - old_pos)))
        new_pos, new_heading, new_vel = self._move_robot(action)
        chord_vel = (new_pos - old_pos) / cfg.dt_s

        if self._crowd is not None:
            self._crowd.step(old_pos, chord_vel, self.goal_m)
        self.frame += 1
        self.robot_pos_m, self.robot_heading_rad, self.robot_vel_mps = (
            new_pos, new_heading, new_vel,
        )
        self._load_peds()
        self.steps += 1

        min_d, min_all, collided = self._distances()
        goal_dist = float(np.hypot(*(self.goal_m - new_pos)))
        if collided:
            self.outcome = Outcome.COLLISION
            reward = REWARD_COLLISION
        elif goal_dist <= cfg.goal_tol_m:
            self.outcome = Outcome.SUCCESS
            reward = REWARD_SUCCESS
        else:
            if self.steps >= self.trial.time_limit_steps:
                self.outcome = Outcome.TIMEOUT
            reward = REWARD_PROGRESS * (old_goal_dist - goal_dist)
        terminated = self.outcome in (Outcome.COLLISION, Outcome.SUCCESS)
        truncated = self.outcome is Outcome.TIMEOUT
        return self._observation(), reward, terminated, truncated, self._info(min_d, min_all)

    # -- internals -------------------------------------------------------------------------
    def _move_robot(self, action: Action) -> tuple[np.ndarray, float, np.ndarray]:
        cfg = self.config
        if isinstance(action, HolonomicAction):
            v = np.array([action.vx_mps, action.vy_mps], dtype=float)
            speed = float(np.hypot(*v))
            if speed > cfg.v_max_mps:
                v *= cfg.v_max_mps / speed
            heading = float(math.atan2(v[1], v[0])) if speed > 1e-9 else self.robot_heading_rad
            return self.robot_pos_m + v * cfg.dt_s, heading, v
        fwd = float(np.clip(action.v_mps, -cfg.v_max_mps, cfg.v_max_mps))
        w = float(np.clip(action.omega_radps, -cfg.omega_max_radps, cfg.omega_max_radps))
        pos, heading = integrate_unicycle(
            self.robot_pos_m, self.robot_heading_rad, fwd, w, cfg.dt_s
        )
        return pos, heading, fwd * np.array([math.cos(heading), math.sin(heading)])

    def _load_peds(self) -> None:
        if self._crowd is not None:
            self.ped_ids = self._crowd.ids
            self.ped_pos_m = self._crowd.pos_m
            self.ped_vel_mps = self._crowd.vel_mps
            self.ped_first_frame = self._crowd.first_frame
        else:
            ids, pos, vel = self.trajectories.at(self.frame)
            self.ped_ids, self.ped_pos_m, self.ped_vel_mps = ids, pos, vel
            self.ped_first_frame = self.tracks.first_frame[self.tracks.rows(ids)]

    def _distances(self) -> tuple[float, float, bool]:
        """(min distance over non-grace pedestrians, over all, collision?)."""
        if self.ped_pos_m.shape[0] == 0:
            return math.inf, math.inf, False
        d = np.hypot(*(self.ped_pos_m - self.robot_pos_m).T)
        can_collide = (self.frame - self.ped_first_frame) > self.config.grace_frames
        min_all = float(d.min())
        if not can_collide.any():
            return math.inf, min_all, False
        min_d = float(d[can_collide].min())
        return min_d, min_all, min_d < self.config.collision_dist_m

    def _observation(self) -> Observation:
        cfg = self.config
        common: dict[str, Any] = dict(
            t_s=self.steps * cfg.dt_s,
            dt_s=cfg.dt_s,
            robot_pos_m=self.robot_pos_m.copy(),
            robot_vel_mps=self.robot_vel_mps.copy(),
            robot_heading_rad=self.robot_heading_rad,
            goal_m=self.goal_m.copy(),
            scene=self.trajectories.scene,
        )
        if cfg.perception == "perfect":
            return Observation(
                **common,
                ped_ids=np.array(self.ped_ids, dtype=np.int64),
                ped_pos_m=np.array(self.ped_pos_m, dtype=float).reshape(-1, 2),
                ped_vel_mps=np.array(self.ped_vel_mps, dtype=float).reshape(-1, 2),
            )
        lc = cfg.lidar
        pts, hit = simulate_scan(
            self.robot_pos_m, self.ped_pos_m, radius_m=lc.radius_m,
            resolution_deg=lc.resolution_deg, noise_m=lc.noise_m, max_range_m=lc.max_range_m,
            rng=self._rng,
        )
        vel = np.asarray(self.ped_vel_mps, dtype=float).reshape(-1, 2)[hit]
        return Observation(**common, scan_m=pts, scan_vel_mps=vel)

    def _info(self, min_d: float, min_all: float) -> dict[str, Any]:
        return {
            "outcome": self.outcome,
            "min_dist_m": min_d,
            "min_dist_all_m": min_all,
            "t_s": self.steps * self.config.dt_s,
            "frame": self.frame,
            "n_peds": int(self.ped_pos_m.shape[0]),
        }
