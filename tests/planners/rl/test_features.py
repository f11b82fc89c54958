"""crowdattn-rl inputs: goal frame, robot state, nearest people, action conversions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planners.rl.features import (
    ROBOT_STATE_DIM,
    FeatureConfig,
    action_to_world,
    goal_frame,
    holonomic_to_unicycle,
    human_features,
    predict_constant_velocity,
    robot_state,
    to_frame,
)


def test_goal_frame_axes_and_rotation():
    ex = goal_frame(np.array([[1.0, 1.0], [0.0, 0.0]]), np.array([[1.0, 4.0], [0.0, 0.0]]))
    np.testing.assert_allclose(ex, [[0.0, 1.0], [1.0, 0.0]])  # goal straight up; at the goal
    # world +x seen from a frame whose +x is world +y: it points to -y
    np.testing.assert_allclose(to_frame(np.array([[1.0, 0.0]]), ex[:1]), [[0.0, -1.0]])


def test_robot_state_hand_case():
    state, _ = robot_state(
        np.array([[0.0, 0.0]]), np.array([[0.0, 1.0]]), np.array([math.pi / 2]),
        np.array([[0.0, 3.0]]), v_max_mps=np.array([1.75]), radius_m=np.array([0.5]),
        unicycle=np.array([True]), omega_max_radps=np.array([0.7]),
    )
    assert state.shape == (1, ROBOT_STATE_DIM)
    # 3 m to go, moving 1 m/s straight at the goal, heading aligned with the goal direction
    np.testing.assert_allclose(state[0], [3.0, 1.0, 0.0, 1.75, 0.5, 1.0, 0.0, 1.0, 0.7],
                               atol=1e-6)


def test_constant_velocity_prediction():
    traj = predict_constant_velocity(np.array([[[1.0, 2.0]]]), np.array([[[0.5, -1.0]]]), 2, 0.4)
    np.testing.assert_allclose(traj[0, 0], [[1.0, 2.0], [1.2, 1.6], [1.4, 1.2]])


def test_human_features_nearest_first_masked_and_in_goal_frame():
    fc = FeatureConfig(n_humans=2, n_pred=1, pred_dt_s=1.0, sensor_range_m=5.0)
    robot = np.array([[0.0, 0.0]])
    ex = np.array([[0.0, 1.0]])  # goal frame +x = world +y
    pos = np.array([[[0.0, 3.0], [1.0, 0.0], [0.0, 2.0], [9.0, 0.0]]])
    vel = np.array([[[0.0, 0.0], [0.0, 1.0], [1.0, 0.0], [0.0, 0.0]]])
    present = np.array([[True, False, True, True]])  # (1, 0) absent, (9, 0) beyond range
    feats, mask = human_features(robot, ex, predict_constant_velocity(pos, vel, 1, 1.0),
                                 present, fc)
    assert feats.shape == (1, 2, 4)
    np.testing.assert_array_equal(mask, [[True, True]])
    # nearest (0, 2) moving +x world -> -y goal frame; then (0, 3) standing
    np.testing.assert_allclose(feats[0], [[2.0, 0.0, 2.0, -1.0], [3.0, 0.0, 3.0, 0.0]])

    fc3 = FeatureConfig(n_humans=3, n_pred=1, pred_dt_s=1.0, sensor_range_m=5.0)
    feats3, mask3 = human_features(robot, ex, predict_constant_velocity(pos[:, :2], vel[:, :2],
                                   1, 1.0), present[:, :2], fc3)
    np.testing.assert_array_equal(mask3, [[True, False, False]])
    assert not feats3[0, 1:].any()


def test_action_to_world_clips_to_v_max():
    ex = np.array([[0.0, 1.0], [1.0, 0.0]])
    w = action_to_world(np.array([[3.0, 4.0], [0.5, 0.0]]), ex, np.array([2.0, 0.8]))
    # (3, 4) clipped to (0.6, 0.8); rotated by +90 deg -> (-0.8, 0.6); x 2 m/s
    np.testing.assert_allclose(w, [[-1.6, 1.2], [0.4, 0.0]])


@pytest.mark.parametrize(
    ("vel", "heading", "expected"),
    [
        ((1.0, 0.0), 0.0, (1.0, 0.0)),            # straight ahead
        ((0.0, 1.0), 0.0, (0.0, math.pi / 4)),    # 90 deg left: turn at omega_max, no speed
        ((1.0, 0.05), 0.0, (math.hypot(1, 0.05) * math.cos(math.atan2(0.05, 1.0)),
                            math.atan2(0.05, 1.0) / 0.1)),  # small error: err / dt
        ((-2.0, 0.0), 0.0, (0.0, -math.pi / 4)),  # behind (err = -pi after wrapping): turn only
        ((3.0, 0.0), 0.0, (1.75, 0.0)),           # speed clipped to v_max
        ((0.0, 0.0), 1.0, (0.0, 0.0)),
    ],
)
def test_holonomic_to_unicycle(vel, heading, expected):
    v, w = holonomic_to_unicycle(np.array([vel]), np.array([heading]), 1.75, math.pi / 4, 0.1)
    assert (v[0], w[0]) == pytest.approx(expected)
