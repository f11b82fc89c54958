"""A holonomic policy output on a differential-drive robot.

:func:`holonomic_to_unicycle` turns a world-frame velocity ``(vx, vy)`` into ``(v, omega)``
within the robot's limits, by the rule the RL planner's own unicycle mode uses
(:func:`planners.rl.features.holonomic_to_unicycle`, which it calls; one home for the rule):

1. The heading error ``e`` (wrapped to [-pi, pi)) from the robot's heading to the direction
   of ``(vx, vy)``.
2. ``omega = clip(e / dt, -omega_max, omega_max)``: turn so as to face the wanted direction
   after one control period, as fast as the robot may.
3. ``v = clip(|(vx, vy)| * cos e, 0, v_max)``: drive the part of the wanted velocity that lies
   along the current heading; never backwards, so a wanted direction more than 90 degrees off
   is first turned towards on the spot.
4. A wanted speed under 1e-6 m/s is a stop ``(0, 0)``.
"""

from __future__ import annotations

import numpy as np

from planners.rl.features import holonomic_to_unicycle as _batch_rule
from planners.types import HolonomicAction, UnicycleAction

__all__ = ["holonomic_to_unicycle"]


def holonomic_to_unicycle(
    action: HolonomicAction,
    heading_rad: float,
    *,
    v_max_mps: float,
    omega_max_radps: float,
    dt_s: float,
) -> UnicycleAction:
    """``(vx, vy)`` in m/s, world frame -> ``(v_mps, omega_radps)`` (see the module docstring)."""
    v, omega = _batch_rule(
        np.array([[action.vx_mps, action.vy_mps]]), np.array([heading_rad]),
        np.array([v_max_mps]), np.array([omega_max_radps]), dt_s,
    )
    return UnicycleAction(float(v[0]), float(omega[0]))
