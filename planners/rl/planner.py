"""The registered ``crowdattn-rl`` planner: the trained policy behind the Planner protocol.

Per step (perfect perception: ``obs.ped_pos_m`` / ``obs.ped_vel_mps``), timed as the
pipeline's stages (:data:`planners.types.STAGES`; ``perception`` reads the observation,
``grouping`` is none and takes 0 s):

- ``prediction``: constant-velocity positions of every visible person at ``k * pred_dt_s``,
  ``k = 0..5`` (:func:`~planners.rl.features.predict_constant_velocity`);
- ``representation``: the 9-value robot state and the 20 nearest people in the goal frame
  (:mod:`planners.rl.features`);
- ``mpc`` (the policy): one forward pass of the network with the GRU state carried between
  steps (reset in :meth:`CrowdAttnPlanner.reset`); the *mean* action, so the planner is
  deterministic.

The action ``a`` (goal frame, units of ``v_max``, clipped to ``|a| <= 1``) becomes the world
velocity ``u = v_max * R a``. A holonomic robot gets ``HolonomicAction(u)``; a differential-drive
one (``kinematics="unicycle"``) gets :func:`~planners.rl.features.holonomic_to_unicycle`:
heading error ``err`` towards ``u``, ``omega = clip(err / dt, +-omega_max)``,
``v = clip(|u| cos(err), 0, v_max)``. ``v_max_mps`` is a config value (1.75 m/s in the
benchmark, 0.8 m/s on the field robot); the policy was trained over 0.8-1.75 m/s and sees
``v_max`` in its state.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import torch

from planners.errors import ConfigError
from planners.rl.checkpoint import DEFAULT_CHECKPOINT, load_policy
from planners.rl.features import (
    action_to_world,
    holonomic_to_unicycle,
    human_features,
    predict_constant_velocity,
    robot_state,
)
from planners.rl.policy import as_tensors
from planners.threads import ThreadLimit
from planners.types import (
    HolonomicAction,
    Kinematics,
    Observation,
    PlanResult,
    UnicycleAction,
)

NAME = "crowdattn-rl"


class CrowdAttnPlanner:
    """The trained crowdattn-rl policy as a :class:`~planners.types.Planner`.

    Parameters
    ----------
    name : registry name.
    checkpoint : policy checkpoint (default: the committed
        ``planners/checkpoints/crowdattn_rl.pt``).
    kinematics : ``holonomic`` or ``unicycle``.
    v_max_mps : speed limit.
    omega_max_radps : yaw-rate limit (unicycle).
    num_threads : torch and BLAS threads while the network runs (1 suits a planner step: a
        benchmark worker on the default pool oversubscribes the cores; None leaves them), see
        :class:`planners.threads.ThreadLimit`.
    """

    def __init__(
        self, *, name: str = NAME, checkpoint: str | Path | None = None,
        kinematics: Kinematics = "holonomic", v_max_mps: float = 1.75,
        omega_max_radps: float = math.pi / 4, num_threads: int | None = 1,
    ) -> None:
        if kinematics not in ("holonomic", "unicycle"):
            raise ConfigError(f"kinematics must be 'holonomic' or 'unicycle', got {kinematics!r}")
        if not (v_max_mps > 0 and omega_max_radps > 0):
            raise ConfigError("v_max_mps and omega_max_radps must be > 0")
        self.name = name
        self.kinematics: Kinematics = kinematics
        self.v_max_mps = float(v_max_mps)
        self.omega_max_radps = float(omega_max_radps)
        self.checkpoint = Path(checkpoint) if checkpoint is not None else DEFAULT_CHECKPOINT
        self.num_threads = num_threads
        self._threads = ThreadLimit(num_threads)
        self.policy_, self.env_config_, _ = load_policy(self.checkpoint)
        self._dt_s = self.env_config_.dt_s
        self._hidden = self.policy_.initial_state(1)
        self.act(Observation(  # warm-up: the first real step is not slower than the others
            t_s=0.0, dt_s=self._dt_s, robot_pos_m=np.zeros(2), robot_vel_mps=np.zeros(2),
            robot_heading_rad=0.0, goal_m=np.array([1.0, 0.0]),
            ped_pos_m=np.array([[0.0, 2.0]]), ped_vel_mps=np.zeros((1, 2)),
        ))
        self._hidden = self.policy_.initial_state(1)

    def reset(self, *, scene: str, goal_m: np.ndarray, dt_s: float) -> None:
        if not dt_s > 0:
            raise ConfigError(f"dt_s must be > 0, got {dt_s}")
        self._dt_s = float(dt_s)
        self._hidden = self.policy_.initial_state(1)

    def act(self, obs: Observation) -> PlanResult:
        fc = self.env_config_.features
        t0 = time.perf_counter()
        pos = np.asarray(obs.ped_pos_m, float).reshape(1, -1, 2)
        vel = np.asarray(obs.ped_vel_mps, float).reshape(1, -1, 2)
        robot = np.asarray(obs.robot_pos_m, float).reshape(1, 2)
        t_perception = time.perf_counter()
        traj = predict_constant_velocity(pos, vel, fc.n_pred, fc.pred_dt_s)
        t1 = time.perf_counter()
        state, ex = robot_state(
            robot, np.asarray(obs.robot_vel_mps, float).reshape(1, 2),
            np.array([obs.robot_heading_rad]), np.asarray(obs.goal_m, float).reshape(1, 2),
            v_max_mps=np.array([self.v_max_mps]),
            radius_m=np.array([self.env_config_.reward.collision_dist_m]),
            unicycle=np.array([self.kinematics == "unicycle"]),
            omega_max_radps=np.array([self.omega_max_radps]),
        )
        humans, mask = human_features(robot, ex, traj, np.ones(pos.shape[:2], bool), fc)
        t2 = time.perf_counter()
        with self._threads, torch.inference_mode():
            mean, _, _, self._hidden = self.policy_(*as_tensors(state, humans, mask), self._hidden)
        u = action_to_world(mean.numpy().astype(float), ex, np.array([self.v_max_mps]))
        if self.kinematics == "holonomic":
            action: HolonomicAction | UnicycleAction = HolonomicAction(u[0, 0], u[0, 1])
        else:
            v, w = holonomic_to_unicycle(u, np.array([obs.robot_heading_rad]), self.v_max_mps,
                                         self.omega_max_radps, self._dt_s)
            action = UnicycleAction(v[0], w[0])
        t3 = time.perf_counter()
        return PlanResult(action, {
            "perception": t_perception - t0, "grouping": 0.0, "prediction": t1 - t_perception,
            "representation": t2 - t1, "mpc": t3 - t2,
        })

