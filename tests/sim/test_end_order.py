"""CrowdEnv's end checks in one order: collision before goal (REFERENCE), as the field agent
does (tests/agent/test_rules.py)."""

from __future__ import annotations

import pytest

from planners.sim.env import CrowdEnv
from planners.types import BenchmarkTrial, HolonomicAction, Outcome
from tests.factories import line, make_traj


@pytest.mark.parametrize(("ped_x", "outcome"), [(2.5, Outcome.COLLISION),
                                                (2.8, Outcome.SUCCESS)])
def test_collision_is_checked_before_the_goal(ped_x: float, outcome: Outcome) -> None:
    # A pedestrian stands at (ped_x, 0) from frame 0; the trial starts at frame 20 (past the
    # appearance grace) with the robot at x = 2.05 and the goal at x = 3 (1.0 m tolerance).
    # One step at 1 m/s: x = 2.15, 0.85 m from the goal (reached) and 0.35 m from the
    # pedestrian at 2.5 (< 0.5 m: a collision at the same step) -> collision. At 2.8 the
    # pedestrian is 0.65 m away -> success.
    env = CrowdEnv(make_traj({1: (0, line((ped_x, 0.0), (ped_x, 0.0), 300))}))
    env.reset(seed=0, options={"trial": BenchmarkTrial(0, "test", "flow", (2.05, 0.0),
                                                       (3.0, 0.0), 20, 200)})
    _, reward, terminated, truncated, info = env.step(HolonomicAction(1.0, 0.0))
    assert env.robot_pos_m == pytest.approx([2.15, 0.0])
    assert terminated and not truncated
    assert info["outcome"] is outcome
    assert reward == (-20.0 if outcome is Outcome.COLLISION else 10.0)
    assert info["min_dist_m"] == pytest.approx(ped_x - 2.15)
