"""Simulated LiDAR against hand-computed geometry and the loop-over-rays reference."""

from __future__ import annotations

import numpy as np
import pytest

from planners.errors import ConfigError
from planners.sim.lidar import LidarConfig, n_rays, ray_angles, simulate_scan
from tests.sim.scan_oracle import simulate_scan_naive

R = 0.5


def _ray_of(points: np.ndarray, robot: np.ndarray = np.zeros(2)) -> np.ndarray:
    """Ray index (0.25 deg rays) of noise-free points."""
    ang = np.arctan2(points[:, 1] - robot[1], points[:, 0] - robot[0]) % (2 * np.pi)
    return np.rint(ang / np.deg2rad(0.25)).astype(int) % 1440


def test_1440_rays_at_quarter_degree():
    assert n_rays(0.25) == 1440
    a = ray_angles(0.25)
    assert a.shape == (1440,)
    assert a[1] == pytest.approx(np.deg2rad(0.25))
    assert LidarConfig().n_rays == 1440


def test_circle_ahead_range_on_the_axis_ray():
    d = 4.0
    pts, idx = simulate_scan(np.zeros(2), np.array([[d, 0.0]]))
    rng_m = np.hypot(pts[:, 0], pts[:, 1])
    on_axis = _ray_of(pts) == 0
    assert on_axis.sum() == 1
    assert rng_m[on_axis][0] == pytest.approx(d - R, abs=1e-12)
    assert pts[on_axis][0] == pytest.approx([d - R, 0.0], abs=1e-12)
    # half-angle asin(r/d) = 7.18 deg: rays -7.0..7.0 deg hit (57 rays), 7.25 does not.
    assert idx.size == 57
    assert np.all(idx == 0)


def test_robot_offset_origin():
    robot = np.array([2.0, -3.0])
    pts, _ = simulate_scan(robot, np.array([[2.0, 1.0]]))  # straight up, d = 4
    up = _ray_of(pts, robot) == 360  # 90 deg
    assert pts[up][0] == pytest.approx([2.0, 0.5], abs=1e-12)


def test_circle_behind_seen_only_by_backward_rays():
    pts, _ = simulate_scan(np.zeros(2), np.array([[-3.0, 0.0]]))
    assert pts.shape[0] > 0
    assert np.all(pts[:, 0] < 0)  # every point is on the back side
    back = _ray_of(pts) == 720  # 180 deg
    assert pts[back][0] == pytest.approx([-2.5, 0.0], abs=1e-12)


def test_no_points_behind_robot_for_a_forward_circle():
    # A full-line solver would also return the circle's mirror points at x < 0.
    pts, _ = simulate_scan(np.zeros(2), np.array([[3.0, 1.0]]))
    assert pts.shape[0] > 0
    assert np.all(pts[:, 0] > 0)
    assert np.all(np.abs(np.arctan2(pts[:, 1] - 0, pts[:, 0]) - np.arctan2(1, 3)) < np.arcsin(
        R / np.hypot(3, 1)) + 1e-9)


def test_near_circle_hides_far_circle_behind_it():
    peds = np.array([[6.0, 0.0], [3.0, 0.0]])  # far one first: index order must not matter
    pts, idx = simulate_scan(np.zeros(2), peds)
    near_half = np.arcsin(R / 3.0)
    far_half = np.arcsin(R / 6.0)
    ang = np.arctan2(pts[:, 1], pts[:, 0])
    # The far circle lies entirely inside the near one's shadow: it gives no point at all.
    assert far_half < near_half
    assert np.all(idx == 1)
    assert np.all(np.abs(ang) <= near_half + 1e-9)


def test_partial_occlusion_far_circle_seen_outside_shadow():
    peds = np.array([[3.0, 0.0], [6.0, 0.8]])
    pts, idx = simulate_scan(np.zeros(2), peds)
    ang = np.arctan2(pts[:, 1], pts[:, 0])
    shadow = np.abs(ang) <= np.arcsin(R / 3.0)
    assert np.all(idx[shadow] == 0)
    assert np.any(idx == 1)
    assert np.all(np.abs(ang[idx == 1]) > np.arcsin(R / 3.0) - 1e-9)


def test_points_lie_on_their_circles_without_noise():
    rng = np.random.default_rng(3)
    peds = rng.uniform(-8, 8, size=(30, 2))
    robot = np.array([0.3, -0.2])
    peds = peds[np.hypot(*(peds - robot).T) > 1.0]
    pts, idx = simulate_scan(robot, peds)
    assert idx.dtype == np.int64
    assert np.hypot(*(pts - peds[idx]).T) == pytest.approx(np.full(idx.size, R), abs=1e-9)
    # Each point is the first hit on its ray: no circle is crossed closer than it.
    u = (pts - robot) / np.hypot(*(pts - robot).T)[:, None]
    t_hit = np.hypot(*(pts - robot).T)
    w = peds - robot
    tc = u @ w.T
    disc = R * R - ((w**2).sum(1)[None, :] - tc**2)
    t_near = np.where(disc >= 0, tc - np.sqrt(np.maximum(disc, 0)), np.inf)
    t_near = np.where(t_near > 0, t_near, np.inf)
    assert np.all(t_near.min(axis=1) >= t_hit - 1e-9)


def test_noise_bounded_and_seeded():
    peds = np.array([[4.0, 0.0], [0.0, -5.0]])
    clean, idx = simulate_scan(np.zeros(2), peds)
    noisy, idx2 = simulate_scan(np.zeros(2), peds, rng=np.random.default_rng(7))
    again, _ = simulate_scan(np.zeros(2), peds, rng=np.random.default_rng(7))
    np.testing.assert_array_equal(idx, idx2)
    err = noisy - clean
    assert np.abs(err).max() <= 0.05
    assert np.abs(err).max() > 0.03  # the noise is really there (about 200 draws)
    np.testing.assert_array_equal(noisy, again)


def test_index_array_names_the_right_pedestrian():
    peds = np.array([[0.0, 3.0], [3.0, 0.0], [0.0, -3.0], [-3.0, 0.0]])
    pts, idx = simulate_scan(np.zeros(2), peds)
    for k in range(4):
        sel = pts[idx == k]
        assert sel.shape[0] > 0
        assert np.hypot(*(sel - peds[k]).T).max() == pytest.approx(R, abs=1e-9)
    assert np.all(np.diff(_ray_of(pts)) > 0)  # ordered by ray angle


def test_max_range_and_empty_inputs():
    pts, idx = simulate_scan(np.zeros(2), np.array([[41.0, 0.0]]))
    assert pts.shape == (0, 2) and idx.shape == (0,)
    pts, _ = simulate_scan(np.zeros(2), np.array([[40.4, 0.0]]))  # near side at 39.9 m
    assert pts.shape[0] > 0
    pts, idx = simulate_scan(np.zeros(2), np.zeros((0, 2)))
    assert pts.shape == (0, 2) and idx.shape == (0,)


def test_robot_inside_circle_sees_a_ring_at_the_exit():
    c = np.array([[0.2, 0.0]])
    pts, idx = simulate_scan(np.zeros(2), c)
    assert pts.shape == (1440, 2) and np.all(idx == 0)
    assert np.hypot(*(pts - c[0]).T) == pytest.approx(np.full(1440, R), abs=1e-9)
    # forward ray exits at x = 0.7, backward ray at x = -0.3
    assert pts[0] == pytest.approx([0.7, 0.0])
    assert pts[720] == pytest.approx([-0.3, 0.0], abs=1e-12)


def test_matches_loop_over_rays_reference():
    for seed in range(25):
        rng = np.random.default_rng(seed)
        robot = rng.uniform(-3, 3, 2)
        peds = rng.uniform(-10, 10, size=(int(rng.integers(1, 35)), 2))
        a, ia = simulate_scan(robot, peds, rng=np.random.default_rng(seed))
        b, ib = simulate_scan_naive(robot, peds, rng=np.random.default_rng(seed))
        np.testing.assert_array_equal(ia, ib)
        np.testing.assert_allclose(a, b, atol=1e-12)


def test_matches_the_reference_with_other_settings_and_the_robot_inside_a_circle():
    lidar = LidarConfig(radius_m=0.3, resolution_deg=1.0, noise_m=0.0, max_range_m=5.0)
    for seed in range(10):
        rng = np.random.default_rng(100 + seed)
        peds = rng.uniform(-8, 8, size=(int(rng.integers(1, 20)), 2))
        peds[0] = rng.uniform(-0.2, 0.2, 2)  # the robot (at the origin) stands in circle 0
        a, ia = simulate_scan(np.zeros(2), peds, 0.3, 1.0, 0.0, 5.0)
        b, ib = simulate_scan_naive(np.zeros(2), peds, lidar)
        assert ia.shape == (360,)  # every ray leaves circle 0: a full ring
        np.testing.assert_array_equal(ia, ib)
        np.testing.assert_allclose(a, b, atol=1e-12)


def test_config_validation():
    with pytest.raises(ConfigError):
        LidarConfig(resolution_deg=0.7)
    with pytest.raises(ConfigError):
        LidarConfig(radius_m=0)
    with pytest.raises(ConfigError):
        simulate_scan(np.zeros(2), np.ones((1, 2)) * 3, noise_m=-1)
