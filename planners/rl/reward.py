"""The crowdattn-rl reward (REFERENCE section 1.7), batched over robots.

Per step, with ``d_goal`` the robot-goal distance before / after the step, ``d_min`` the
smallest robot-person centre distance after it, and ``c = d_min - collision_dist_m`` the
clearance:

- collision (``d_min < collision_dist_m``): ``success_reward``'s counterpart
  ``collision_reward`` (-20), the episode ends;
- goal reached (``d_goal <= goal_tol_m``): ``success_reward`` (+10), the episode ends;
- otherwise the sum of
  - potential shaping ``progress_weight * (d_goal_before - d_goal_after)`` (2 x progress),
  - discomfort ``-discomfort_weight * (discomfort_dist_m - c)`` when ``c < discomfort_dist_m``
    (0.25 m), else 0,
  - predicted collision: with ``p_hat_ik`` person i's constant-velocity prediction ``k``
    steps (``k * pred_dt_s``) ahead, ``k = 1..n_pred``, the term is
    ``predicted_weight * min_{i,k} [|robot_now - p_hat_ik| < collision_dist_m] *
    collision_reward / 2**k``: the robot's *current* position against people's *future*
    positions (as in Liu et al.), the earliest predicted overlap counting most and only the
    worst person counting. With ``predicted_weight = 0.1`` the term is -1 at one step ahead,
    -0.5 at two, ..., -0.0625 at five, so it lies in [-1, 0]. Liu et al.'s unweighted form
    (-10 at one step) made a few steps in someone's predicted path cost more than a
    collision: our first run learned to accept collisions (success stuck at 0.72 with 25 %
    collisions, below driving straight at the goal); hence the weight.

Margins (issue 23; all off by default, so the committed policy's reward is unchanged):

- ``collision_dist_m`` 0.6 (the training preset) ends an episode 0.1 m before the
  benchmark's 0.5 m would;
- ``discomfort_replaces_progress``: inside the discomfort zone (``d_min <
  collision_dist_m + discomfort_dist_m``, 0.95 m with 0.6 + 0.35) the step earns the
  discomfort penalty *instead of* the progress term, so driving on past someone at arm's
  length pays nothing (the default adds the two: full-speed progress, +0.35 per step,
  outweighed the at most -0.125 penalty, and cutting close paid);
- ``zone_keeps_regress`` (with ``discomfort_replaces_progress``): in the zone only the
  progress *gained* is dropped; a step away from the goal still costs its
  ``progress_weight * (d_goal_after - d_goal_before)``. Without it the replaced term is not
  potential-based: backing away inside someone's zone was free and the same metres, won
  back outside it, paid again, so a loop that passes through the zone earned reward. With
  it the progress paid over an episode never exceeds ``progress_weight`` x the start-goal
  distance. (Off in the measured runs; turned on in later phases it did not raise
  validation success: docs/rl.md, "Fifth session".)
- ``predicted_dist_m``: the distance of the predicted-collision test (None: the collision
  distance);
- time to collision (``ttc_horizon_s`` > 0 and ``ttc_weight``): with ``t*`` the smallest
  time at which the robot and a person, both keeping their velocities after the step, come
  closer than ``collision_dist_m``
  (:func:`planners.geometry.velocity_obstacle.time_to_collision`; ``inf`` when never), the
  term ``-ttc_weight * max(0, 1 - t* / ttc_horizon_s)``: 0 beyond the horizon, the whole
  weight at contact. Unlike the predicted-collision term it sees the robot's own motion, so
  driving at full speed into a closing gap costs before the gap is gone, and braking (or
  stepping aside) lifts the cost at once. Needs the robot's and the people's velocities.
- speed near people (``near_speed_weight`` > 0): ``-near_speed_weight * |v_robot| *
  max(0, 1 - c / discomfort_dist_m)``, the robot's speed (m/s) after the step weighted from 0
  at the discomfort zone's edge to 1 at the collision distance. Braking lifts it; so does
  leaving the zone, but only slowly at speed, so where the time-to-collision term makes
  fleeing pay, this one makes it cost. Needs the robot's velocity.

The time-out step gets the non-terminal reward (the episode is cut, not ended).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planners.errors import ConfigError
from planners.geometry.velocity_obstacle import time_to_collision
from planners.sim.env import REWARD_COLLISION, REWARD_PROGRESS, REWARD_SUCCESS


@dataclass(frozen=True)
class RewardConfig:
    """Reward weights (defaults: REFERENCE section 1.7 and the benchmark's distances)."""

    success_reward: float = REWARD_SUCCESS
    collision_reward: float = REWARD_COLLISION
    progress_weight: float = REWARD_PROGRESS
    discomfort_dist_m: float = 0.25
    discomfort_weight: float = 0.5
    predicted_weight: float = 0.1
    collision_dist_m: float = 0.5
    goal_tol_m: float = 0.5
    discomfort_replaces_progress: bool = False
    zone_keeps_regress: bool = False
    predicted_dist_m: float | None = None
    ttc_horizon_s: float = 0.0
    ttc_weight: float = 0.0
    near_speed_weight: float = 0.0

    def __post_init__(self) -> None:
        if not (self.collision_dist_m > 0 and self.goal_tol_m > 0):
            raise ConfigError("RewardConfig.collision_dist_m and goal_tol_m must be > 0")
        if self.discomfort_dist_m < 0 or self.discomfort_weight < 0 or self.predicted_weight < 0:
            raise ConfigError("RewardConfig discomfort distance and weight must be >= 0")
        if self.predicted_dist_m is not None and not self.predicted_dist_m > 0:
            raise ConfigError("RewardConfig.predicted_dist_m must be > 0 (or None)")
        if not (self.ttc_horizon_s >= 0 and self.ttc_weight >= 0):
            raise ConfigError("RewardConfig.ttc_horizon_s and ttc_weight must be >= 0")
        if not self.near_speed_weight >= 0:
            raise ConfigError("RewardConfig.near_speed_weight must be >= 0")

    @property
    def predicted_test_m(self) -> float:
        """The distance of the predicted-collision test."""
        return self.collision_dist_m if self.predicted_dist_m is None else self.predicted_dist_m


@dataclass(frozen=True, eq=False)
class StepReward:
    """One step's reward for B robots: ``reward (B,)``, ``collided (B,)``, ``reached (B,)``,
    and the non-terminal parts ``progress``, ``discomfort``, ``predicted``, ``ttc``,
    ``near_speed`` (B,) for logging."""

    reward: np.ndarray
    collided: np.ndarray
    reached: np.ndarray
    progress: np.ndarray
    discomfort: np.ndarray
    predicted: np.ndarray
    ttc: np.ndarray
    near_speed: np.ndarray


def compute_reward(
    goal_dist_before_m: np.ndarray,
    goal_dist_after_m: np.ndarray,
    robot_pos_m: np.ndarray,
    traj_m: np.ndarray,
    present: np.ndarray,
    *,
    config: RewardConfig,
    collidable: np.ndarray | None = None,
    robot_vel_mps: np.ndarray | None = None,
    ped_vel_mps: np.ndarray | None = None,
) -> StepReward:
    """The reward of one step (module docstring), batched.

    Parameters
    ----------
    goal_dist_before_m, goal_dist_after_m : (B,) robot-goal distances before / after the step.
    robot_pos_m : (B, 2) robot positions after the step.
    traj_m : (B, P, 1 + n_pred, 2) people's positions after the step and their
        constant-velocity predictions (step ``k`` is ``k * pred_dt_s`` ahead).
    present : (B, P) bool, which slots hold a person.
    config : weights.
    collidable : (B, P) bool, who can cause a collision (None: everyone present); the others
        still count for the discomfort and predicted-collision terms (the benchmark's rule
        that someone who appeared less than 1 s ago cannot cause a collision).
    robot_vel_mps : (B, 2) robot velocities after the step; ped_vel_mps : (B, P, 2) the
        people's: needed by the time-to-collision term (``config.ttc_horizon_s`` > 0).
    """
    dist = np.hypot(*np.moveaxis(traj_m - robot_pos_m[:, None, None, :], -1, 0))  # (B, P, K+1)
    dist = np.where(present[:, :, None], dist, np.inf)
    d_min = dist[:, :, 0].min(axis=1, initial=np.inf)
    if collidable is None:
        collided = d_min < config.collision_dist_m
    else:
        d_hit = np.where(collidable, dist[:, :, 0], np.inf).min(axis=1, initial=np.inf)
        collided = d_hit < config.collision_dist_m
    reached = ~collided & (goal_dist_after_m <= config.goal_tol_m)
    progress = config.progress_weight * (goal_dist_before_m - goal_dist_after_m)
    clearance = d_min - config.collision_dist_m
    discomfort = np.where(
        clearance < config.discomfort_dist_m,
        -config.discomfort_weight * (config.discomfort_dist_m - clearance),
        0.0,
    )
    n_pred = traj_m.shape[2] - 1
    if n_pred:
        k = np.arange(1, n_pred + 1)
        weights = config.predicted_weight * config.collision_reward / 2.0**k  # (K,)
        overlap = dist[:, :, 1:] < config.predicted_test_m  # (B, P, K)
        predicted = np.where(overlap, weights, 0.0).min(axis=(1, 2), initial=0.0)
    else:
        predicted = np.zeros_like(d_min)
    if config.discomfort_replaces_progress:
        in_zone = clearance < config.discomfort_dist_m
        kept = np.minimum(progress, 0.0) if config.zone_keeps_regress else 0.0
        progress = np.where(in_zone, kept, progress)
    ttc = np.zeros_like(d_min)
    if config.ttc_horizon_s > 0 and config.ttc_weight > 0:
        if robot_vel_mps is None or ped_vel_mps is None:
            raise ConfigError("the time-to-collision term needs robot_vel_mps and ped_vel_mps")
        rel = traj_m[:, :, 0] - robot_pos_m[:, None, :]                    # (B, P, 2)
        w = np.asarray(robot_vel_mps, float)[:, None, :] - ped_vel_mps      # (B, P, 2)
        t = np.where(present, time_to_collision(rel, w, config.collision_dist_m), np.inf)
        t_min = t.min(axis=1, initial=np.inf)
        ttc = -config.ttc_weight * np.clip(1.0 - t_min / config.ttc_horizon_s, 0.0, 1.0)
    near_speed = np.zeros_like(d_min)
    if config.near_speed_weight > 0 and config.discomfort_dist_m > 0:
        if robot_vel_mps is None:
            raise ConfigError("the speed-near-people term needs robot_vel_mps")
        speed = np.hypot(*np.asarray(robot_vel_mps, float).T)
        closeness = np.clip(1.0 - clearance / config.discomfort_dist_m, 0.0, 1.0)
        near_speed = -config.near_speed_weight * speed * closeness
    reward = np.where(
        collided,
        config.collision_reward,
        np.where(reached, config.success_reward,
                 progress + discomfort + predicted + ttc + near_speed),
    )
    return StepReward(reward, collided, reached, progress, discomfort, predicted, ttc,
                      near_speed)
