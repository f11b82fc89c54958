"""Egg-shaped personal space against REFERENCE.md §1.3's check values (c = 0.35)."""

from __future__ import annotations

import numpy as np
import pytest

from planners.geometry import egg_boundary, personal_space
from planners.geometry.egg import egg_angles

FRONT, SIDE, REAR = 0.0, np.pi / 2, np.pi


@pytest.mark.parametrize(
    ("speed", "front", "side", "rear"),
    [(0.0, 0.592, 0.5, 0.5), (1.3, 0.954, 0.779, 0.675)],
)
def test_check_values(speed: float, front: float, side: float, rear: float) -> None:
    got = personal_space(np.array([FRONT, SIDE, -SIDE, REAR]), speed)
    np.testing.assert_allclose(got, [front, side, side, rear], atol=5e-4)


def test_hand_computed_front_and_univ_constant() -> None:
    # 1.3 m/s front: sqrt(c * 2 * 1.3); c = 0.25 (UNIV): sqrt(0.65) = 0.806
    assert personal_space(0.0, 1.3) == pytest.approx(np.sqrt(0.35 * 2.6))
    assert personal_space(0.0, 1.3, size_const=0.25) == pytest.approx(np.sqrt(0.65))
    # slower than 0.5 m/s behaves as 0.5 m/s; the sign of the speed is ignored
    assert personal_space(0.3, 0.2) == pytest.approx(personal_space(0.3, 0.5))
    assert personal_space(0.3, -1.3) == pytest.approx(personal_space(0.3, 1.3))


def test_front_half_is_half_open_and_angles_wrap() -> None:
    # theta = -90 deg is front, +90 deg rear; both reduce to the side value (cos = 0)
    s = personal_space(np.array([-np.pi / 2, np.pi / 2]), 1.3)
    np.testing.assert_allclose(s, np.sqrt(0.35 * 2 * 1.3 * 2 / 3))
    # just behind the side axis uses the rear semi-axis: smaller than just in front
    eps = 1e-3
    front, rear = personal_space(np.array([np.pi / 2 - eps, np.pi / 2 + eps]), 1.3)
    assert rear < front
    np.testing.assert_allclose(personal_space(2 * np.pi + 0.1, 1.3), personal_space(0.1, 1.3))


def test_offset_and_floor() -> None:
    assert personal_space(0.0, 1.3, offset_m=0.5) == pytest.approx(np.sqrt(0.91) - 0.5)
    assert personal_space(np.pi, 0.0, offset_m=0.5) == pytest.approx(1e-4)
    assert personal_space(np.pi, 0.0, offset_m=2.0) == pytest.approx(1e-4)


def test_broadcasting_shape() -> None:
    theta = np.linspace(-np.pi, np.pi, 7)
    speeds = np.array([[0.0], [1.0], [2.0]])
    assert personal_space(theta, speeds).shape == (3, 7)


def test_boundary_world_frame_and_heading() -> None:
    pos = np.array([[1.0, 2.0], [-3.0, 0.5]])
    vel = np.array([[0.0, 1.3], [0.0, 0.0]])  # heading +y; standing faces +x
    b = egg_boundary(pos, vel, n_points=20)
    assert b.shape == (2, 20, 2)
    ang = egg_angles(20)
    k_front = int(np.argmin(np.abs(ang)))  # theta = 0
    k_rear = int(np.argmin(np.abs(np.abs(ang) - np.pi)))
    np.testing.assert_allclose(b[0, k_front], [1.0, 2.0 + 0.9539392], atol=1e-6)
    np.testing.assert_allclose(b[0, k_rear], [1.0, 2.0 - 0.6745369], atol=1e-6)
    np.testing.assert_allclose(b[1, k_front], [-3.0 + 0.5916080, 0.5], atol=1e-6)
    # every point at the radius of its angle
    r = np.hypot(*(b[0] - pos[0]).T)
    np.testing.assert_allclose(r, personal_space(ang, 1.3))


def test_boundary_counter_clockwise_and_batched() -> None:
    b = egg_boundary(np.zeros((4, 3, 2)), np.full((4, 3, 2), 0.7), n_points=16)
    assert b.shape == (4, 3, 16, 2)
    x, y = b[0, 0, :, 0], b[0, 0, :, 1]
    area = 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)
    assert area > 0


def test_too_few_points() -> None:
    with pytest.raises(ValueError, match="n_points"):
        egg_boundary(np.zeros(2), np.zeros(2), n_points=2)
