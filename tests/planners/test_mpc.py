"""Rollout fans, the cost against a hand-computed case, and the controller's choices."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planners.errors import ConfigError
from planners.mpc import (
    MpcConfig,
    RobotState,
    SamplingMpc,
    discount_weights,
    holonomic_fan,
    holonomic_rollouts,
    rollout_costs,
    unicycle_fan,
    unicycle_rollouts,
)
from planners.types import HolonomicAction, UnicycleAction


def _square(center, half):
    cx, cy = center
    return np.array([[cx - half, cy - half], [cx + half, cy - half], [cx + half, cy + half],
                     [cx - half, cy + half]])


def test_public_rollout_arrays():
    r = holonomic_rollouts(v_max_mps=1.75, horizon=8, dt_s=0.1)
    assert isinstance(r, np.ndarray) and r.shape == (109, 8, 2)
    np.testing.assert_array_equal(r, holonomic_fan().offsets_m)
    assert unicycle_rollouts().shape == (82, 8, 2)
    # a 5-step horizon at half speed: straight full-speed rollouts end at 5 * 0.1 * 0.875
    r5 = holonomic_rollouts(v_max_mps=0.875, horizon=5)
    assert r5.shape == (109, 5, 2)
    np.testing.assert_allclose(np.linalg.norm(r5[0, -1]), 0.4375)


def test_holonomic_count_and_end_points():
    ro = holonomic_fan()
    assert ro.offsets_m.shape == (109, 8, 2)
    assert ro.commands.shape == (109, 2)
    # standing still is last and never moves
    np.testing.assert_array_equal(ro.offsets_m[-1], 0.0)
    np.testing.assert_array_equal(ro.commands[-1], 0.0)
    # index 0 = heading -180 deg from +y (pointing -y), full speed, straight: ends at (0, -1.4)
    np.testing.assert_allclose(ro.offsets_m[0, -1], [0.0, -1.4], atol=1e-12)
    np.testing.assert_allclose(ro.commands[0], [0.0, -1.75], atol=1e-12)
    ends = np.linalg.norm(ro.offsets_m[:-1, -1], axis=1).reshape(12, 3, 3)
    # every straight rollout ends at 8 * 0.1 * speed
    np.testing.assert_allclose(ends[:, :, 0], np.broadcast_to([1.4, 1.4 * 2 / 3, 1.4 / 3], (12, 3)))
    # quarter-turn fan: a quarter arc of length L has radius r = 2L / pi and chord r * sqrt(2)
    quarter = holonomic_fan(arc_turn="quarter-turn").offsets_m[:-1, -1]
    chord = 2 * 1.4 / math.pi * math.sqrt(2)
    np.testing.assert_allclose(np.linalg.norm(quarter, axis=1).reshape(12, 3, 3)[:, 0, 1:], chord)
    # 11 distinct directions: -180 and +180 coincide
    straight_dirs = np.round(ro.offsets_m[:-1:9, -1], 9)
    assert len({tuple(p) for p in straight_dirs}) == 11


def test_holonomic_arcs_turn_left_and_right():
    ro = holonomic_fan()
    # heading index 6 is +16.4 deg from +y; take the one closest to +y ... use index of
    # heading 0 by construction: find straight full-speed rollout ending nearest (0, 1.4)
    straight = ro.offsets_m[0:108:9, -1]
    i = int(np.argmin(np.linalg.norm(straight - [0.0, 1.4], axis=1)))
    base = 9 * i
    left_end = ro.offsets_m[base + 1, -1]
    right_end = ro.offsets_m[base + 2, -1]
    heading = np.arctan2(straight[i, 1], straight[i, 0])
    lateral = np.array([-np.sin(heading), np.cos(heading)])  # left of the heading
    assert left_end @ lateral > 0.5
    assert right_end @ lateral < -0.5
    # arc speed is constant: every step's displacement is the same chord
    steps = np.diff(np.concatenate([np.zeros((1, 2)), ro.offsets_m[base + 1]]), axis=0)
    np.testing.assert_allclose(np.linalg.norm(steps, axis=1), np.linalg.norm(steps[0]))


@pytest.mark.parametrize("fraction, turn_deg", [(1.0, 720 / 7), (2 / 3, 480 / 7), (1 / 3, 240 / 7)])
def test_shared_radius_arc_end_headings(fraction, turn_deg):
    """Every speed turns on R = v_max dt (K - 1) / (pi / 2): 102.9, 68.6 and 34.3 deg over K = 8."""
    ro = holonomic_fan()
    speed_idx = [1.0, 2 / 3, 1 / 3].index(fraction)
    radius = 1.75 * 0.1 * 7 / (math.pi / 2)
    for heading_idx in (0, 4, 7):
        straight = ro.offsets_m[9 * heading_idx + 3 * speed_idx]
        h0 = math.atan2(straight[-1, 1], straight[-1, 0])
        for shape, sign in ((1, 1.0), (2, -1.0)):  # left, right
            arc = ro.offsets_m[9 * heading_idx + 3 * speed_idx + shape]
            # end heading = h0 + turn; the chord to the end point points at h0 + turn / 2
            seg = arc[-1] - arc[-2]
            chord_dir = math.atan2(arc[-1, 1], arc[-1, 0])
            turn = math.degrees(2 * ((chord_dir - h0 + math.pi) % (2 * math.pi) - math.pi))
            assert turn == pytest.approx(sign * turn_deg, abs=1e-9)
            end_heading = math.atan2(seg[1], seg[0])  # last chord: heading at step 7.5
            expected = h0 + sign * math.radians(turn_deg) * 7.5 / 8
            assert math.cos(end_heading - expected) == pytest.approx(1.0, abs=1e-12)
            chord = 2 * radius * math.sin(math.radians(turn_deg) / 2)
            assert np.linalg.norm(arc[-1]) == pytest.approx(chord, rel=1e-12)


def test_unicycle_count_and_ends():
    ro = unicycle_fan()
    assert ro.offsets_m.shape == (82, 8, 2)
    np.testing.assert_array_equal(ro.commands[-1], [0.0, 0.0])
    # full speed, zero yaw rate: (0.8, 0) command, ends 0.64 m along +x
    i = int(np.flatnonzero((ro.commands[:, 0] == 0.8) & (np.abs(ro.commands[:, 1]) < 1e-12))[0])
    np.testing.assert_allclose(ro.offsets_m[i, -1], [0.64, 0.0], atol=1e-12)
    # heading pi/2 rotates the fan to +y
    ro90 = unicycle_fan(heading_rad=math.pi / 2)
    np.testing.assert_allclose(ro90.offsets_m[i, -1], [0.0, 0.64], atol=1e-12)


def test_cost_no_shapes_is_goal_distance():
    cfg = MpcConfig()
    pts = np.array([[[0.1 * k, 0.0] for k in range(1, 9)]])  # ends at (0.8, 0)
    c = rollout_costs(pts, np.zeros((8, 0, 4, 2)), np.array([3.8, 4.0]), cfg)
    assert c[0] == pytest.approx(0.35 * 5.0)


def test_cost_by_hand():
    cfg = MpcConfig()
    # a rollout along +x at 0.5 m per step; a 1 m square centred at (2.5, 0) every step
    pts = np.array([[[0.5 * k, 0.0] for k in range(1, 9)]])  # x = 0.5 .. 4.0
    sq = _square((2.5, 0.0), 0.5)  # x in [2, 3]
    shapes = np.broadcast_to(sq, (8, 1, 4, 2))
    # signed distances: x=0.5 ->1.5, 1->1, 1.5->0.5, 2->0, 2.5->-0.5, 3->0, 3.5->0.5, 4->1
    d = np.array([1.5, 1.0, 0.5, 0.0, -0.5, 0.0, 0.5, 1.0])
    collision = sum(0.9**k * math.exp(-d[k]) for k in range(8))  # first point weighted 1
    # first inside point is k=5 (x = 2.5); last free point x = 2.0; goal at (6, 3)
    goal = np.array([6.0, 3.0])
    expected = 0.65 * collision + 0.35 * math.hypot(4.0, 3.0)
    c = rollout_costs(pts, shapes, goal, cfg, start_m=np.zeros(2))
    assert c[0] == pytest.approx(expected, rel=1e-12)


def test_first_point_inside_uses_start():
    cfg = MpcConfig(collision_weight=0.0, goal_weight=1.0)
    pts = np.array([[[0.5 * k, 0.0] for k in range(1, 9)]])
    shapes = np.broadcast_to(_square((0.5, 0.0), 0.25), (8, 1, 4, 2))
    c = rollout_costs(pts, shapes, np.array([10.0, 0.0]), cfg, start_m=np.array([-1.0, 0.0]))
    assert c[0] == pytest.approx(11.0)


def test_picks_rollout_towards_goal_without_obstacles():
    mpc = SamplingMpc()
    robot = RobotState(np.array([1.0, 2.0]))
    goal = np.array([1.0, 12.0])  # straight up +y
    a = mpc.command(robot, np.zeros((8, 0, 4, 2)), goal)
    assert a.kind == "holonomic"
    # without shapes the cost is 0.35 * distance of the end point to the goal: the winner is
    # the rollout ending nearest the goal. (0 deg from +y is not among linspace(-180, 180, 12),
    # so the winner is an arc starting at -16.4 deg and bending back towards +y.)
    ends = mpc.rollouts_world(robot)[:, -1]
    assert mpc.last_index_ == int(np.argmin(np.linalg.norm(ends - goal, axis=1)))
    assert a.vy_mps > 1.6 and abs(a.vx_mps) < 0.6  # mostly towards +y at nearly full speed


def test_obstacle_in_the_way_makes_it_deviate():
    mpc = SamplingMpc()
    robot = RobotState(np.zeros(2))
    goal = np.array([0.0, 10.0])
    free = mpc.command(robot, np.zeros((8, 0, 4, 2)), goal)
    wall = np.broadcast_to(_square((0.0, 1.2), 0.6), (8, 1, 4, 2))
    blocked = mpc.command(robot, wall, goal)
    assert free != blocked
    # the chosen rollout never enters the square
    best = mpc.rollouts_world(robot)[mpc.last_index_]
    from planners.geometry.polygon import signed_distance

    assert signed_distance(best[None], wall).min() >= 0.0


def test_unicycle_controller_turns_to_goal():
    mpc = SamplingMpc(MpcConfig(kinematics="unicycle", v_max_mps=0.8))
    a = mpc.command(RobotState(np.zeros(2), heading_rad=0.0), np.zeros((8, 0, 4, 2)), [0.0, 5.0])
    assert a.kind == "unicycle"
    assert a.omega_radps == pytest.approx(math.pi / 4)  # full left turn towards +y


def test_config_validation():
    with pytest.raises(ConfigError):
        MpcConfig(discount=0.0)
    with pytest.raises(ConfigError):
        MpcConfig(kinematics="tank")  # type: ignore[arg-type]


def test_rollouts_and_cost_are_injected():
    from planners.mpc import HolonomicFan, Rollouts

    steps = np.arange(1, 9)[:, None] * np.array([0.1, 0.0])  # (8, 2): 1 m/s along +x
    fan = HolonomicFan(Rollouts(np.stack([steps, -steps]), np.array([[1.0, 0.0], [-1.0, 0.0]])))
    robot, goal, shapes = RobotState(np.zeros(2)), np.array([5.0, 0.0]), np.zeros((8, 0, 4, 2))
    default = SamplingMpc(rollouts=fan)
    assert default.n_rollouts == 2
    assert default.command(robot, shapes, goal) == HolonomicAction(1.0, 0.0)  # towards the goal

    def westward(pts, shapes, goal, start, centres):  # prefers the rollout ending furthest west
        return pts[:, -1, 0]

    mpc = SamplingMpc(rollouts=fan, cost=westward)
    assert mpc.command(robot, shapes, goal) == HolonomicAction(-1.0, 0.0)
    np.testing.assert_allclose(mpc.last_costs_, [0.8, -0.8])


def test_discount_weights_start_at_one():
    w = discount_weights(0.9, 8)
    np.testing.assert_allclose(w, [1.0, 0.9, 0.81, 0.729, 0.6561, 0.59049, 0.531441, 0.4782969])


def test_pedestrian_rule_by_hand():
    """A rollout enters an egg at its third point: from there on the centre distance is negated."""
    cfg = MpcConfig()
    pts = np.array([[[0.5 * k, 0.0] for k in range(1, 9)]])  # x = 0.5 .. 4.0
    centre = np.array([1.5, 0.2])
    egg = _square((1.5, 0.2), 0.3)  # x in [1.2, 1.8], y in [-0.1, 0.5]: holds (1.5, 0) only
    shapes = np.broadcast_to(egg, (8, 1, 4, 2))
    centres = np.broadcast_to(centre, (8, 1, 2))
    dc = [math.hypot(0.5 * k - 1.5, 0.2) for k in range(1, 9)]
    d = [dc[0], dc[1]] + [-x for x in dc[2:]]  # inside at k = 3, and every later step counts
    goal = np.array([6.0, 3.0])
    expected = 0.65 * sum(0.9**i * math.exp(-d[i]) for i in range(8)) + 0.35 * math.hypot(5.0, 3.0)
    c = rollout_costs(pts, shapes, goal, cfg, start_m=np.zeros(2), centres_m=centres)
    assert c[0] == pytest.approx(expected, rel=1e-12)
    # the boundary rule on the same case: signed distance, leaves the square at x = 2
    b = rollout_costs(pts, shapes, goal, cfg, start_m=np.zeros(2))
    assert b[0] != pytest.approx(c[0])


def test_first_step_safety_filter_keeps_clear_of_people():
    """No shapes, goal straight ahead, a person where the best first step would land."""
    mpc = SamplingMpc()
    robot, goal = RobotState(np.zeros(2)), np.array([10.0, 0.0])
    free = np.zeros((8, 0, 4, 2))
    mpc.command(robot, free, goal)
    first = mpc.rollouts_world(robot)[mpc.last_index_, 0]
    person = np.broadcast_to([0.7, 0.0], (8, 1, 2))  # 0.53 m ahead of that first point
    assert np.linalg.norm(first - person[0, 0]) < 0.6
    mpc.command(robot, free, goal, None, person)
    chosen = mpc.rollouts_world(robot)[mpc.last_index_, 0]
    assert np.linalg.norm(chosen - person[0, 0]) >= 0.6
    # everyone too close: the rollout with the largest clearance (standing still is 0.17 m away)
    crowd = np.broadcast_to(np.zeros((1, 2)), (8, 1, 2)) + [0.3, 0.0]
    mpc.command(robot, free, goal, None, crowd)
    gaps = np.linalg.norm(mpc.rollouts_world(robot)[:, 0] - [0.3, 0.0], axis=1)
    assert mpc.last_index_ == int(np.argmax(gaps))
    off = SamplingMpc(MpcConfig(clearance_m=0.0))
    off.command(robot, free, goal, None, person)
    assert np.allclose(off.rollouts_world(robot)[off.last_index_, 0], first)


def test_unicycle_fan_turns_in_place_as_an_option():
    paper, ours = unicycle_fan(), unicycle_fan(turn_in_place=True)
    assert paper.offsets_m.shape == (82, 8, 2) and ours.offsets_m.shape == (90, 8, 2)
    np.testing.assert_array_equal(ours.offsets_m[:81], paper.offsets_m[:81])  # same arcs
    w = math.pi / 4 * np.array([-1.0, -0.75, -0.5, -0.25, 0.25, 0.5, 0.75, 1.0])
    np.testing.assert_allclose(ours.commands[81:89], np.stack([np.zeros(8), w], axis=1))
    np.testing.assert_array_equal(ours.offsets_m[81:], 0.0)  # a turn in place stays put
    np.testing.assert_array_equal(ours.commands[-1], [0.0, 0.0])
    assert SamplingMpc(MpcConfig(kinematics="unicycle")).n_rollouts == 90
    assert SamplingMpc(MpcConfig(kinematics="unicycle", turn_in_place=False)).n_rollouts == 82


# The pose the DDS robot froze at in a loaded CI run (tests/agent/test_ros2_backend.py): facing
# away from the goal, every forward arc of 0.8 s ends farther from it than standing still.
FROZEN = RobotState(np.array([5.4834, 0.9614]), heading_rad=-1.1977)
FIELD_GOAL = np.array([9.0, 4.5])
NO_SHAPES = np.zeros((8, 0, 4, 2))


def test_paper_unicycle_fan_stops_for_good_with_the_goal_behind():
    mpc = SamplingMpc(MpcConfig(kinematics="unicycle", v_max_mps=0.8, turn_in_place=False))
    assert mpc.command(FROZEN, NO_SHAPES, FIELD_GOAL) == UnicycleAction(0.0, 0.0)


@pytest.mark.parametrize(("heading", "omega"), [
    (-1.1977, math.pi / 4),  # goal at +0.79 rad: left (counter-clockwise) is shorter
    (math.pi, -math.pi / 4),  # goal at +0.79 rad from heading pi: right is shorter
])
def test_turn_in_place_towards_the_goal_breaks_the_tie(heading: float, omega: float):
    mpc = SamplingMpc(MpcConfig(kinematics="unicycle", v_max_mps=0.8))
    robot = RobotState(FROZEN.pos_m, heading_rad=heading)
    a = mpc.command(robot, NO_SHAPES, FIELD_GOAL)
    assert a == UnicycleAction(0.0, omega)
    # stopping and every turn in place cost the same: the tie rule chose, not the cost
    costs, best = mpc.last_costs_, mpc.last_index_
    assert costs is not None and best is not None
    assert costs[best] == costs[-1] == costs.min()


def test_facing_the_goal_a_tie_still_stops():
    # a wall across the way 0.3 m ahead: every forward arc costs more than standing still;
    # stopping and the turns in place tie, and facing the goal stopping has the least heading
    # error, so the paper's choice is kept
    wall = np.array([[0.3, -3.0], [3.0, -3.0], [3.0, 3.0], [0.3, 3.0]])
    shapes = np.repeat(wall[None, None], 8, axis=0)  # (K, 1, 4, 2)
    mpc = SamplingMpc(MpcConfig(kinematics="unicycle", v_max_mps=0.8))
    a = mpc.command(RobotState(np.zeros(2), heading_rad=0.0), shapes, np.array([5.0, 0.0]))
    costs = mpc.last_costs_
    assert costs is not None
    assert a == UnicycleAction(0.0, 0.0) and mpc.last_index_ == 89
    np.testing.assert_array_equal(costs[81:89], costs[-1])  # the turns tie with stopping


def test_unicycle_turns_round_and_reaches_a_goal_behind_it():
    def drive(turn_in_place: bool) -> tuple[float, int]:
        mpc = SamplingMpc(MpcConfig(kinematics="unicycle", v_max_mps=0.8,
                                    turn_in_place=turn_in_place))
        pos, heading, goal = np.zeros(2), math.pi, np.array([4.0, 0.5])  # goal behind
        for k in range(200):
            if np.linalg.norm(goal - pos) <= 0.3:
                return float(np.linalg.norm(goal - pos)), k
            a = mpc.command(RobotState(pos, heading_rad=heading), NO_SHAPES, goal)
            assert isinstance(a, UnicycleAction)
            th = heading + a.omega_radps * 0.1  # the exact arc of (v, omega) over 0.1 s
            if abs(a.omega_radps) > 1e-12:
                step = a.v_mps / a.omega_radps * np.array(
                    [math.sin(th) - math.sin(heading), math.cos(heading) - math.cos(th)])
            else:
                step = a.v_mps * 0.1 * np.array([math.cos(heading), math.sin(heading)])
            pos, heading = pos + step, th
        return float(np.linalg.norm(goal - pos)), 200

    left_m, steps = drive(turn_in_place=True)
    assert left_m <= 0.3 and steps < 120, (left_m, steps)  # ~4 s turning, ~5 s driving
    assert drive(turn_in_place=False) == (pytest.approx(math.hypot(4.0, 0.5)), 200)  # frozen
