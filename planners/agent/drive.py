"""A holonomic policy output on a differential-drive robot.

:func:`holonomic_to_unicycle` turns a world-frame velocity ``(vx, vy)`` into ``(v, omega)``
within the robot's limits:

1. ``speed = min(|(vx, vy)|, v_max)``; below 1 mm/s the command is a stop ``(0, 0)``.
2. The heading error ``e`` (wrapped to [-pi, pi)) from the robot's heading to the direction
   of ``(vx, vy)``.
3. ``omega = clip(e / dt, -omega_max, omega_max)``: turn so as to face the wanted direction
   after one control period, as fast as the robot may.
4. ``v = speed * max(0, cos e)``: drive the part of the wanted velocity that lies along the
   current heading; never backwards, so a wanted direction more than 90 degrees off is first
   turned towards on the spot.
"""

from __future__ import annotations

import math

from planners.types import HolonomicAction, UnicycleAction

__all__ = ["holonomic_to_unicycle"]

_STOP_MPS = 1e-3


def holonomic_to_unicycle(
    action: HolonomicAction,
    heading_rad: float,
    *,
    v_max_mps: float,
    omega_max_radps: float,
    dt_s: float,
) -> UnicycleAction:
    """``(vx, vy)`` in m/s, world frame -> ``(v_mps, omega_radps)`` (see the module docstring)."""
    speed = min(math.hypot(action.vx_mps, action.vy_mps), v_max_mps)
    if speed < _STOP_MPS:
        return UnicycleAction(0.0, 0.0)
    err = math.atan2(action.vy_mps, action.vx_mps) - heading_rad
    err = (err + math.pi) % (2.0 * math.pi) - math.pi
    omega = max(-omega_max_radps, min(omega_max_radps, err / dt_s))
    return UnicycleAction(speed * max(0.0, math.cos(err)), omega)
