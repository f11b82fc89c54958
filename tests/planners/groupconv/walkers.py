"""Hand-made hull sequences for the group-conv tests: small groups walking straight."""

from __future__ import annotations

import numpy as np

from planners.groupconv.data import GroupSequences, group_sequences
from planners.groupconv.raster import Grid
from tests.factories import make_traj


def walking_groups(n_groups: int, seed: int, *, frames: int = 17) -> GroupSequences:
    """``n_groups`` groups of 1-3 people, each walking straight at 0.6-1.5 m/s, far apart
    (one group per 30 m cell), ``frames`` 0.1 s frames: one 16-frame sequence per group."""
    rng = np.random.default_rng(seed)
    tracks = {}
    pid = 0
    t = 0.1 * np.arange(frames)[:, None]
    for g in range(n_groups):
        origin = np.array([30.0 * g, 0.0])
        heading = rng.uniform(0, 2 * np.pi)
        v = rng.uniform(0.6, 1.5) * np.array([np.cos(heading), np.sin(heading)])
        normal = np.array([-v[1], v[0]]) / np.hypot(*v)
        for m in range(int(rng.integers(1, 4))):
            start = origin + normal * 0.7 * m + rng.normal(0, 0.05, 2)
            tracks[pid] = (0, start + v * t)
            pid += 1
    return group_sequences(make_traj(tracks), grid=Grid(), stride_frames=100)
