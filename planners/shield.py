"""A velocity-obstacle shield over a planner's command (``crowdattn-rl-shield``).

:class:`ShieldedPlanner` composes a holonomic planner (the policy) with a
:class:`VelocityObstacleShield` stage (verb ``check``). Per step:

1. the policy answers with its commanded world velocity ``u``;
2. the shield computes, for ``u``, the time to the first collision with any observed person
   (positions and velocities of the observation, constant velocity,
   :func:`planners.geometry.velocity_obstacle.earliest_collision`; combined radius = robot
   radius + person radius + margin);
3. no collision within the horizon ``T``: ``u`` goes out unchanged. Otherwise ``u`` is
   *replaced* (an intervention) by the admissible velocity closest to it from the sampled
   candidates (``n_speeds`` speeds up to ``v_max`` x ``n_headings`` headings around ``u``,
   plus zero; ties within ``tie_tol_mps`` go to the most progress towards the goal;
   :func:`~planners.geometry.velocity_obstacle.choose_velocity`); with none admissible, the
   candidate whose collision comes latest.

The shield's time is reported in the ``mpc`` stage (it is part of the command). The planner
counts its interventions per trial: :meth:`ShieldedPlanner.episode_metrics` gives
``shield_interventions``, ``shield_steps`` and ``shield_intervention_rate`` (interventions /
steps), which the benchmark stores as columns of the trial's row.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from planners.errors import ConfigError
from planners.geometry.velocity_obstacle import (
    candidate_velocities,
    choose_velocity,
    earliest_collision,
)
from planners.types import HolonomicAction, Kinematics, Observation, Planner, PlanResult

__all__ = ["ShieldConfig", "ShieldDecision", "ShieldedPlanner", "VelocityObstacleShield"]


@dataclass(frozen=True)
class ShieldConfig:
    """The velocity-obstacle shield's numbers.

    Attributes
    ----------
    horizon_s : T, how far ahead a command must be collision-free (s).
    robot_radius_m, person_radius_m : disc radii (m); 0.3 + 0.2 = the benchmark's 0.5 m
        collision distance.
    margin_m : added to the combined radius (m).
    n_speeds, n_headings : candidate grid (speeds ``v_max k / n_speeds``, k = 1..n, x headings
        evenly spaced around the command; zero is always a candidate).
    tie_tol_mps : candidates this close to the best distance to the command tie (m/s).
    """

    horizon_s: float = 3.0
    robot_radius_m: float = 0.3
    person_radius_m: float = 0.2
    margin_m: float = 0.1
    n_speeds: int = 7
    n_headings: int = 16
    tie_tol_mps: float = 0.02

    def __post_init__(self) -> None:
        if not (self.horizon_s > 0 and self.robot_radius_m > 0 and self.person_radius_m >= 0):
            raise ConfigError("ShieldConfig: horizon_s and robot_radius_m must be > 0, "
                              "person_radius_m >= 0")
        if not (self.margin_m >= 0 and self.tie_tol_mps >= 0):
            raise ConfigError("ShieldConfig: margin_m and tie_tol_mps must be >= 0")
        if self.n_speeds < 1 or self.n_headings < 1:
            raise ConfigError("ShieldConfig: n_speeds and n_headings must be >= 1")

    @property
    def radius_m(self) -> float:
        """Combined radius: robot + person + margin (m)."""
        return self.robot_radius_m + self.person_radius_m + self.margin_m


@dataclass(frozen=True)
class ShieldDecision:
    """What the shield did with one command: the velocity sent (m/s), whether it replaced the
    command, and the command's time to collision (s, ``inf`` if none)."""

    velocity_mps: np.ndarray
    replaced: bool
    command_ttc_s: float


class VelocityObstacleShield:
    """The shield stage: ``check(obs, command) -> ShieldDecision`` (module docstring).

    Parameters
    ----------
    config : the shield's numbers.
    v_max_mps : the robot's speed limit (m/s): the fastest candidate.
    """

    def __init__(self, config: ShieldConfig, v_max_mps: float) -> None:
        if not v_max_mps > 0:
            raise ConfigError(f"v_max_mps must be > 0, got {v_max_mps}")
        self.config = config
        self.v_max_mps = float(v_max_mps)

    def check(self, obs: Observation, command_mps: np.ndarray) -> ShieldDecision:
        """The velocity to send instead of ``command_mps (2,)`` (world frame, m/s), given the
        people of ``obs`` (``ped_pos_m``, ``ped_vel_mps``)."""
        c = self.config
        u = np.asarray(command_mps, float).reshape(2)
        robot = np.asarray(obs.robot_pos_m, float).reshape(2)
        pos = np.asarray(obs.ped_pos_m, float).reshape(-1, 2)
        vel = np.asarray(obs.ped_vel_mps, float).reshape(-1, 2)
        ttc = float(earliest_collision(u[None], robot, pos, vel, c.radius_m)[0])
        if ttc >= c.horizon_s:
            return ShieldDecision(u, False, ttc)
        delta = np.asarray(obs.goal_m, float).reshape(2) - robot
        dist = float(np.hypot(*delta))
        goal_dir = delta / dist if dist > 1e-9 else np.array([1.0, 0.0])
        cand = candidate_velocities(u, goal_dir, self.v_max_mps, c.n_speeds, c.n_headings)
        times = earliest_collision(cand, robot, pos, vel, c.radius_m)
        k = choose_velocity(u, cand, times, horizon_s=c.horizon_s, goal_dir=goal_dir,
                            tie_tol_mps=c.tie_tol_mps)
        return ShieldDecision(cand[k], True, ttc)


class ShieldedPlanner:
    """A holonomic planner followed by a :class:`VelocityObstacleShield` (a
    :class:`~planners.types.Planner`; module docstring).

    Parameters
    ----------
    name : registry name.
    policy : the planner whose command is checked (holonomic).
    shield : the shield stage.
    """

    def __init__(self, *, name: str, policy: Planner, shield: VelocityObstacleShield) -> None:
        if policy.kinematics != "holonomic":
            raise ConfigError(f"the velocity-obstacle shield checks holonomic commands; "
                              f"{policy.name!r} is {policy.kinematics!r}")
        self.name = name
        self.kinematics: Kinematics = "holonomic"
        self.policy = policy
        self.shield = shield
        self.interventions_ = 0
        self.steps_ = 0

    def reset(self, *, scene: str, goal_m: np.ndarray, dt_s: float) -> None:
        self.policy.reset(scene=scene, goal_m=goal_m, dt_s=dt_s)
        self.interventions_ = 0
        self.steps_ = 0

    def act(self, obs: Observation) -> PlanResult:
        plan = self.policy.act(obs)
        t0 = time.perf_counter()
        a = plan.action
        if not isinstance(a, HolonomicAction):  # guarded in __init__; a policy may still lie
            raise ConfigError(f"{self.policy.name!r} answered a {a.kind!r} action")
        decision = self.shield.check(obs, np.array([a.vx_mps, a.vy_mps]))
        self.steps_ += 1
        self.interventions_ += int(decision.replaced)
        action = (HolonomicAction(*decision.velocity_mps) if decision.replaced else a)
        timings = dict(plan.timings_s)
        timings["mpc"] = timings.get("mpc", 0.0) + (time.perf_counter() - t0)
        return PlanResult(action, timings)

    def episode_metrics(self) -> dict[str, float]:
        """The trial's shield columns: interventions (steps whose command was replaced),
        steps, and their ratio (NaN before the first step)."""
        rate = self.interventions_ / self.steps_ if self.steps_ else math.nan
        return {"shield_interventions": float(self.interventions_),
                "shield_steps": float(self.steps_), "shield_intervention_rate": rate}
