"""The camera detector model (planners.camera): field of view, range, noise, dropouts, restarts."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planners.camera import FIELD_CAMERA, CameraConfig, detect, in_view, tracked_view
from planners.errors import ConfigError


def _at(bearing_deg: float, dist_m: float) -> list[float]:
    b = math.radians(bearing_deg)
    return [dist_m * math.cos(b), dist_m * math.sin(b)]


def test_in_view_edges_of_the_field_of_view_and_range() -> None:
    cam = CameraConfig(fov_deg=90.0, range_m=8.0)
    # robot heading +y (90 deg): bearings relative to it are the angles below minus 90
    rel = np.array([[_at(90, 3), _at(90 + 45, 3), _at(90 - 44.9, 3), _at(90 + 45.2, 3),
                     _at(270, 1), _at(90, 8.0), _at(90, 8.01)]])
    seen = in_view(rel, np.array([math.pi / 2]), cam)
    assert seen.tolist() == [[True, True, True, False, False, True, False]]


def test_in_view_wraps_the_bearing_and_all_round_sees_everyone_in_range() -> None:
    # heading 179 deg: a person at bearing -179 deg is 2 deg off the heading
    rel = np.array([[_at(-179, 2), _at(0, 2)]])
    assert in_view(rel, np.array([math.radians(179)]), CameraConfig(fov_deg=10)).tolist() == [
        [True, False]]
    assert in_view(rel, np.array([0.0]), CameraConfig(range_m=1.9)).tolist() == [[False, False]]
    assert in_view(rel, np.array([0.0]), CameraConfig()).tolist() == [[True, True]]


def test_detect_drops_everyone_at_dropout_one_and_keeps_absent_slots_out() -> None:
    pos = np.array([[[1.0, 0.0], [2.0, 0.0], [3.0, 0.0]]])
    present = np.array([[True, True, False]])
    rng = np.random.default_rng(0)
    seen, _ = detect(pos, present, np.zeros((1, 2)), np.zeros(1), config=CameraConfig(), rng=rng)
    assert seen.tolist() == [[True, True, False]]
    seen, _ = detect(pos, present, np.zeros((1, 2)), np.zeros(1),
                     config=CameraConfig(p_dropout=1.0), rng=rng)
    assert not seen.any()


def test_detect_noise_and_dropout_rates_match_the_config() -> None:
    n = 20000
    pos = np.tile([[[4.0, 1.0]]], (1, n, 1))
    cam = CameraConfig(noise_m=0.05, p_dropout=0.1)
    seen, noisy = detect(pos, np.ones((1, n), bool), np.zeros((1, 2)), np.zeros(1),
                         config=cam, rng=np.random.default_rng(3))
    assert abs(1.0 - seen.mean() - 0.1) < 0.01
    err = (noisy - pos)[seen]
    assert np.allclose(err.mean(axis=0), 0.0, atol=0.002)
    assert np.allclose(err.std(axis=0), 0.05, rtol=0.03)


def test_tracked_view_perfect_camera_is_the_truth() -> None:
    rng = np.random.default_rng(1)
    pos = rng.uniform(-5, 5, (2, 6, 2))
    vel = rng.uniform(-1, 1, (2, 6, 2))
    present = rng.random((2, 6)) < 0.7
    assert CameraConfig().perfect and not FIELD_CAMERA.perfect
    p, v, seen = tracked_view(pos, vel, present, np.zeros((2, 2)), np.zeros(2),
                              config=CameraConfig(), rng=rng)
    np.testing.assert_array_equal(seen, present)
    np.testing.assert_array_equal(p[seen], pos[seen])
    np.testing.assert_array_equal(v[seen], vel[seen])


def test_tracked_view_restarted_tracks_report_zero_velocity() -> None:
    pos = np.array([[[1.0, 0.0], [2.0, 0.0]]])
    vel = np.array([[[0.5, 0.0], [0.0, 1.0]]])
    args = (pos, vel, np.ones((1, 2), bool), np.zeros((1, 2)), np.zeros(1))
    _, v, seen = tracked_view(*args, config=CameraConfig(p_id_switch=1.0),
                              rng=np.random.default_rng(0))
    assert seen.all() and not v.any()
    _, v, _ = tracked_view(*args, config=CameraConfig(vel_noise_mps=0.1),
                           rng=np.random.default_rng(0))
    assert not np.array_equal(v, vel) and np.abs(v - vel).max() < 0.6


@pytest.mark.parametrize("bad", [dict(fov_deg=0.0), dict(fov_deg=361.0), dict(range_m=0.0),
                                 dict(noise_m=-0.1), dict(p_dropout=1.5),
                                 dict(p_id_switch=-0.01), dict(vel_noise_mps=math.nan)])
def test_bad_camera_config_is_rejected(bad: dict[str, float]) -> None:
    with pytest.raises(ConfigError, match=next(iter(bad))):
        CameraConfig(**bad)
