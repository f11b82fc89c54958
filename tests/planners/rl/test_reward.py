"""The crowdattn-rl reward on hand-made states."""

from __future__ import annotations

import numpy as np
import pytest

from planners.rl.features import predict_constant_velocity
from planners.rl.reward import RewardConfig, compute_reward

CFG = RewardConfig()


def _reward(before, after, robot, peds, vels=None, pred_dt=0.25, n_pred=5):
    peds = np.asarray(peds, float).reshape(1, -1, 2)
    vels = np.zeros_like(peds) if vels is None else np.asarray(vels, float).reshape(1, -1, 2)
    traj = predict_constant_velocity(peds, vels, n_pred, pred_dt)
    present = np.ones(peds.shape[:2], bool)
    return compute_reward(np.array([before]), np.array([after]), np.array([robot], float), traj,
                          present, config=CFG)


def test_goal_and_collision_are_terminal_rewards():
    r = _reward(0.8, 0.4, (0.0, 0.0), [(5.0, 5.0)])
    assert r.reached[0] and not r.collided[0] and r.reward[0] == 10.0
    r = _reward(3.0, 2.9, (0.0, 0.0), [(0.3, 0.3)])  # centre distance 0.42 < 0.5
    assert r.collided[0] and r.reward[0] == -20.0
    r = _reward(0.8, 0.4, (0.0, 0.0), [(0.3, 0.3)])  # collision wins over the goal
    assert r.collided[0] and not r.reached[0] and r.reward[0] == -20.0


def test_potential_shaping_far_from_everyone():
    r = _reward(5.0, 4.85, (0.0, 0.0), [(5.0, 5.0)])
    assert r.reward[0] == pytest.approx(2 * 0.15)
    r = _reward(5.0, 5.1, (0.0, 0.0), [])  # nobody around, moving away
    assert r.reward[0] == pytest.approx(-0.2)


def test_discomfort_under_a_quarter_metre_of_clearance():
    r = _reward(5.0, 5.0, (0.0, 0.0), [(0.6, 0.0)])  # clearance 0.1 m
    assert r.discomfort[0] == pytest.approx(-0.5 * 0.15)
    assert r.reward[0] == pytest.approx(-0.075)
    r = _reward(5.0, 5.0, (0.0, 0.0), [(0.76, 0.0)])  # clearance 0.26 m: none
    assert r.discomfort[0] == 0.0


def test_predicted_collision_earliest_step_of_the_worst_person():
    # person 1.9 m away walking at us at 2 m/s: 1.4, 0.9, 0.4, 0.1, 0.6 m at k = 1..5, so
    # k = 3 (0.75 s) is the first predicted overlap
    r = _reward(5.0, 5.0, (0.0, 0.0), [(1.9, 0.0)], vels=[(-2.0, 0.0)])
    assert r.predicted[0] == pytest.approx(0.1 * -20 / 2**3)
    # a second person overlapping one step ahead dominates (min, not sum)
    r = _reward(5.0, 5.0, (0.0, 0.0), [(1.9, 0.0), (0.0, -1.0)],
                vels=[(-2.0, 0.0), (0.0, 3.0)])
    assert r.predicted[0] == pytest.approx(0.1 * -20 / 2**1)
    assert r.reward[0] == pytest.approx(-1.0)
    # walking away: no penalty
    r = _reward(5.0, 5.0, (0.0, 0.0), [(2.0, 0.0)], vels=[(2.0, 0.0)])
    assert r.predicted[0] == 0.0
