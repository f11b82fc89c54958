"""Tests of planners.sim.synthetic (the seeded synthetic crowd)."""

from __future__ import annotations

import numpy as np
import pytest

from planners.errors import ConfigError
from planners.sim.datasets import finite_difference_velocity
from planners.sim.synthetic import synthetic_scene


def test_same_seed_identical_other_seed_different() -> None:
    a, b, c = synthetic_scene(7), synthetic_scene(7), synthetic_scene(8)
    for name in ("frame", "ped_id", "pos_m", "vel_mps"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert a.pos_m.shape != c.pos_m.shape or not np.array_equal(a.pos_m, c.pos_m)


def test_layout_sorted_10hz_and_duration() -> None:
    s = synthetic_scene(0, duration_s=60.0)
    assert s.scene == "synthetic" and s.dt_s == 0.1
    assert s.frame.min() == 0 and s.frame.max() == 599
    key = s.frame * 10**6 + s.ped_id
    assert np.all(np.diff(key) > 0)


@pytest.mark.parametrize("seed", range(5))
def test_region_regularly_holds_five(seed: int) -> None:
    s = synthetic_scene(seed)
    inside = (np.abs(s.pos_m[:, 0]) <= 3.0) & (np.abs(s.pos_m[:, 1]) <= 3.0)
    counts = np.bincount(s.frame[inside], minlength=s.n_frames)
    every_3s = counts[::30]
    assert (every_3s >= 5).mean() >= 0.5
    assert counts.mean() >= 5.0


def test_walks_along_x_or_y_at_walking_speed() -> None:
    s = synthetic_scene(2)
    along = np.max(np.abs(s.vel_mps), axis=1)
    assert along.min() >= 0.8 and along.max() <= 1.5
    side = np.min(np.abs(s.vel_mps), axis=1)
    assert side.max() < 0.4  # sway only
    dirs = np.sign(s.vel_mps[np.arange(len(s.vel_mps)), np.argmax(np.abs(s.vel_mps), 1)])
    axis = np.argmax(np.abs(s.vel_mps), axis=1)
    for ax in (0, 1):
        assert {-1.0, 1.0} <= set(dirs[axis == ax])  # both directions of both axes


def test_velocity_is_the_derivative_of_position() -> None:
    s = synthetic_scene(3)
    fd = finite_difference_velocity(s.frame, s.ped_id, s.pos_m, s.dt_s)
    # the exact velocity and the central difference differ only by the sway's curvature
    assert np.median(np.linalg.norm(fd - s.vel_mps, axis=1)) < 0.02


def test_groups_walk_side_by_side() -> None:
    s = synthetic_scene(4)
    frame = 600
    _, pos, vel = s.at(frame)
    # members of one group share the along-track velocity; their lateral gaps are 0.6-1.2 m
    gaps = []
    for i in range(len(pos)):
        for j in range(i + 1, len(pos)):
            ax = int(np.argmax(np.abs(vel[i])))
            if abs(vel[i, ax] - vel[j, ax]) < 1e-9 and np.argmax(np.abs(vel[j])) == ax:
                lat = abs(pos[i, 1 - ax] - pos[j, 1 - ax])
                along = abs(pos[i, ax] - pos[j, ax])
                assert along < 1.0
                gaps.append(lat)
    assert gaps, "expected at least one group of two or more at frame 600"
    assert min(gaps) >= 0.6 - 0.15


def test_bad_options() -> None:
    with pytest.raises(ConfigError):
        synthetic_scene(duration_s=0)
    with pytest.raises(ConfigError):
        synthetic_scene(flow_share=1.5)
