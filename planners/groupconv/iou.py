"""Intersection over union of convex polygons, computed on a fine raster
(:func:`planners.groupconv.raster.rasterise`; default 0.02 m/px, 4x finer than the model's
grid)."""

from __future__ import annotations

import numpy as np

from planners.groupconv.raster import Grid, rasterise

__all__ = ["iou"]


def iou(a_m: np.ndarray, b_m: np.ndarray, *, res_m: float = 0.02) -> np.ndarray:
    """Intersection over union of pairs of convex polygons, on a fine raster.

    Parameters
    ----------
    a_m, b_m : (N, Va, 2) and (N, Vb, 2) convex polygons in metres (padding allowed).
    res_m : raster resolution (m per pixel).

    Returns
    -------
    (N,) IoU in [0, 1] (1 where both are empty or degenerate to nothing on the raster).
    """
    a = np.asarray(a_m, dtype=float)
    b = np.asarray(b_m, dtype=float)
    both = np.concatenate([a.reshape(a.shape[0], -1, 2), b.reshape(b.shape[0], -1, 2)], axis=1)
    lo, hi = both.min(axis=1), both.max(axis=1)
    centre = 0.5 * (lo + hi)
    size = int(np.ceil(float((hi - lo).max(initial=0.0)) / res_m)) + 2
    grid = Grid(max(size, 4), res_m)
    ia, ib = rasterise(a, centre, grid), rasterise(b, centre, grid)
    inter = (ia & ib).sum(axis=(1, 2))
    union = (ia | ib).sum(axis=(1, 2))
    return np.where(union > 0, inter / np.maximum(union, 1), 1.0)
