"""The test oracle of :func:`planners.sim.lidar.simulate_scan`: the obvious loop over rays.

Written apart from the library's code (none of its private helpers), so that it checks the
vectorised scan instead of sharing its mistakes. ``tests/sim/test_lidar.py`` compares the two;
``python -m tests.benchmarks.lidar_speed`` times them side by side.
"""

from __future__ import annotations

import math

import numpy as np

from planners.sim.lidar import LidarConfig

DEFAULT = LidarConfig()


def simulate_scan_naive(
    robot_xy: np.ndarray, ped_xy: np.ndarray, lidar: LidarConfig = DEFAULT, *,
    rng: np.random.Generator | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """For each ray ``k * resolution_deg``, the first circle hit at ``0 < t <= max_range_m``.

    The results of :func:`~planners.sim.lidar.simulate_scan` called with the fields of
    ``lidar`` (the same noise draws for the same ``rng`` state: one ``uniform(-noise_m,
    noise_m, (M, 2))`` over the hits). Ties between circles go to the lower index. Returns
    ``(points (M, 2), ped_index (M,))``.
    """
    radius_m, max_range_m = lidar.radius_m, lidar.max_range_m
    origin = np.asarray(robot_xy, dtype=float).reshape(2)
    w = np.asarray(ped_xy, dtype=float).reshape(-1, 2) - origin
    n = round(360.0 / lidar.resolution_deg)
    points, hits = [], []
    for k in range(n):
        a = k * (2.0 * math.pi / n)
        u = np.array([math.cos(a), math.sin(a)])
        best_t, best_j = math.inf, -1
        for j, (wx, wy) in enumerate(w):
            tc = wx * u[0] + wy * u[1]  # along the ray to the closest approach
            disc = radius_m * radius_m - (wx * wx + wy * wy - tc * tc)
            if disc < 0:
                continue
            root = math.sqrt(disc)
            t = tc - root if tc - root > 0 else tc + root  # entry, or the exit from inside
            if 0 < t < best_t:
                best_t, best_j = t, j
        if best_j >= 0 and best_t <= max_range_m:
            points.append(origin + best_t * u)
            hits.append(best_j)
    if not points:
        return np.zeros((0, 2)), np.zeros(0, dtype=np.int64)
    pts = np.asarray(points)
    if rng is not None and lidar.noise_m > 0:
        pts = pts + rng.uniform(-lidar.noise_m, lidar.noise_m, size=pts.shape)
    return pts, np.asarray(hits, dtype=np.int64)
