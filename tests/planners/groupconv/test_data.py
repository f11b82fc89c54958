"""Training sequences: hand-made walks, velocities, the grid-fit rule."""

from __future__ import annotations

import numpy as np

from planners.groupconv.data import fits_grid, group_sequences, history_velocities
from planners.groupconv.raster import Grid
from tests.factories import line, make_traj

from .walkers import walking_groups


def test_history_velocities_by_hand():
    past = np.array([[[0.0, 0.0], [0.1, 0.0], [0.3, 0.1]]])
    v = history_velocities(past, 0.1)
    np.testing.assert_allclose(v, [[[1.0, 0.0], [1.0, 0.0], [2.0, 1.0]]])


def test_fits_grid_by_hand():
    hull = np.array([[[-1.0, 0.0], [2.0, 0.0], [0.0, 1.0]]]).repeat(2, axis=0)
    # 2.0 m reach + 1.0 m/s x 0.8 s = 2.8 m < 3.2 m; at 1.75 m/s 3.4 m > 3.2 m
    assert fits_grid(hull, np.array([1.0, 1.75]), Grid(), horizon_s=0.8).tolist() == [True,
                                                                                       False]


def test_a_pair_walking_together_gives_one_sequence_per_now_frame():
    # two people 0.8 m apart walking +x at 1 m/s for 3 s (31 frames); a third one far away
    # appears late (frame 20) and so has no full 16-frame window before frame 27
    traj = make_traj({
        1: (0, line([0.0, 0.0], [3.0, 0.0], 31)),
        2: (0, line([0.0, 0.8], [3.0, 0.8], 31)),
        3: (20, line([20.0, 0.0], [20.0, 1.0], 11)),
    })
    seqs = group_sequences(traj, grid=Grid(), stride_frames=5)
    # now frames 7, 12, 17, 22 (the last needs frames up to 30)
    assert seqs.frame.tolist() == [7, 12, 17, 22]
    assert seqs.hulls_m.shape[:2] == (4, 16)
    np.testing.assert_allclose(seqs.centre_m, [[0.7, 0.4], [1.2, 0.4], [1.7, 0.4], [2.2, 0.4]],
                               atol=1e-9)
    np.testing.assert_allclose(seqs.vel_mps, [[1.0, 0.0]] * 4, atol=1e-9)
    # constant velocity: every frame's hull is the one now moved by 0.1 m per frame
    h = seqs.hulls_m[0].astype(float)
    for j in range(16):
        np.testing.assert_allclose(h[j].min(axis=0), h[7].min(axis=0) + [0.1 * (j - 7), 0],
                                   atol=1e-5)


def test_walkers_have_one_sequence_per_group():
    seqs = walking_groups(5, seed=0)
    assert len(seqs) == 5
    assert np.all(np.abs(seqs.hulls_m).max(axis=(1, 2, 3)) < Grid().half_width_m)
