"""The simple oracles: no prediction, constant velocity, rigid group shift."""

from __future__ import annotations

import numpy as np
import pytest

from planners.errors import ConfigError
from planners.predictors import (
    ConstantVelocity,
    NoPrediction,
    TrajectoryPredictor,
    extrapolate,
    finite_difference_velocity,
    group_mean_velocity,
    last_known,
    shift_shapes,
)

NAN = np.nan


def _history():
    # entity 0 walks +x at 1 m/s (0.1 m per 0.1 s); entity 1 appeared this step only
    return np.array(
        [
            [[0.0, 0.0], [0.1, 0.0], [0.2, 0.0]],
            [[NAN, NAN], [NAN, NAN], [5.0, 5.0]],
        ]
    )


def test_protocol():
    assert isinstance(NoPrediction(), TrajectoryPredictor)
    assert isinstance(ConstantVelocity(), TrajectoryPredictor)


def test_no_prediction_repeats_last_known():
    out = NoPrediction().predict(_history(), dt_s=0.1, horizon=3)
    assert out.shape == (2, 3, 2)
    np.testing.assert_array_equal(out[0], [[0.2, 0.0]] * 3)
    np.testing.assert_array_equal(out[1], [[5.0, 5.0]] * 3)


def test_constant_velocity_from_last_two_rows():
    out = ConstantVelocity().predict(_history(), dt_s=0.1, horizon=2)
    np.testing.assert_allclose(out[0], [[0.3, 0.0], [0.4, 0.0]])
    np.testing.assert_allclose(out[1], [[5.0, 5.0], [5.0, 5.0]])  # one row: standing


def test_constant_velocity_given_velocity():
    out = ConstantVelocity().predict(
        _history(), dt_s=0.1, horizon=2, velocity_mps=np.array([[0.0, 2.0], [-1.0, 0.0]])
    )
    np.testing.assert_allclose(out[0], [[0.2, 0.2], [0.2, 0.4]])
    np.testing.assert_allclose(out[1], [[4.9, 5.0], [4.8, 5.0]])


def test_last_known_skips_trailing_nan():
    h = np.array([[[1.0, 1.0], [2.0, 2.0], [NAN, NAN]], [[NAN, NAN]] * 3])
    out = last_known(h)
    np.testing.assert_array_equal(out[0], [2.0, 2.0])
    assert np.isnan(out[1]).all()


def test_finite_difference_and_extrapolate():
    v = finite_difference_velocity(_history(), 0.1)
    np.testing.assert_allclose(v, [[1.0, 0.0], [0.0, 0.0]])
    out = extrapolate(np.array([[1.0, 2.0]]), np.array([[1.0, -1.0]]), dt_s=0.5, horizon=2)
    np.testing.assert_allclose(out, [[[1.5, 1.5], [2.0, 1.0]]])


def test_group_mean_velocity_and_shift():
    vel = np.array([[1.0, 0.0], [3.0, 0.0], [0.0, 2.0]])
    mean = group_mean_velocity(vel, np.array([0, 0, 1]), 3)
    np.testing.assert_allclose(mean, [[2.0, 0.0], [0.0, 2.0], [0.0, 0.0]])
    square = np.array([[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]])
    moved = shift_shapes(square, np.array([[2.0, 0.0]]), dt_s=0.1, horizon=3)
    assert moved.shape == (3, 1, 4, 2)
    np.testing.assert_allclose(moved[2, 0], square[0] + [0.6, 0.0])
    # the shape is rigid: edge vectors unchanged
    np.testing.assert_allclose(np.diff(moved[2, 0], axis=0), np.diff(square[0], axis=0))


def test_bad_inputs():
    with pytest.raises(ValueError, match=r"\(n, H>=1, 2\)"):
        NoPrediction().predict(np.zeros((3, 2)), dt_s=0.1, horizon=2)
    with pytest.raises(ConfigError):
        ConstantVelocity().predict(np.zeros((1, 2, 2)), dt_s=0.1, horizon=0)
