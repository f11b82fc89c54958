"""Convex hulls of many point sets at once (vectorised): the points extreme in each of
``n_dirs`` directions, in direction order (:func:`support_hulls`, :func:`group_support_hulls`);
used for the planner's past hulls, where one Qhull call per group and step would cost more than
the model.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

__all__ = ["group_support_hulls", "group_support_hulls_numpy", "support_hulls"]


def support_hulls(points_m: np.ndarray, n_dirs: int = 64) -> np.ndarray:
    """Convex polygons through the points extreme in ``n_dirs`` evenly spaced directions.

    Every vertex is a vertex of the point set's convex hull, counter-clockwise; hull vertices
    whose exterior angle is narrower than ``2 pi / n_dirs`` may be skipped (they lie almost on
    the line of their neighbours), and a vertex extreme in several directions repeats
    (zero-length edges, which :func:`rasterise` and the MPC's signed distance ignore).

    Parameters
    ----------
    points_m : (..., M, 2) point sets (m); pad a short set by repeating one of its points.
    n_dirs : number of directions (64: 5.6 degrees apart).

    Returns
    -------
    (..., n_dirs, 2) polygons (m).
    """
    pts = np.asarray(points_m, dtype=float)
    best = np.argmax(pts @ _directions(n_dirs), axis=-2)  # (..., D)
    return np.take_along_axis(pts, best[..., None], axis=-2)


def _support_kernel(pts: np.ndarray, members: np.ndarray, dirs: np.ndarray, out: np.ndarray
                    ) -> None:  # pragma: no cover - compiled by numba; tested against numpy
    """:func:`group_support_hulls_numpy` as loops, the same float operations and ties (the
    first point, then the first member slot, of equal projections wins).

    ``pts``: (n, F, P, 2); ``members``: (G, m) int64; ``dirs``: (2, D); ``out``: (G, F, D, 2).
    """
    n, f, p = pts.shape[0], pts.shape[1], pts.shape[2]
    g, m = members.shape
    d = dirs.shape[1]
    best_p = np.empty((n, f, d), np.int64)
    value = np.empty((n, f, d))
    for e in range(n):
        for t in range(f):
            for k in range(d):
                cx = dirs[0, k]
                cy = dirs[1, k]
                top = pts[e, t, 0, 0] * cx + pts[e, t, 0, 1] * cy
                arg = 0
                for q in range(1, p):
                    v = pts[e, t, q, 0] * cx + pts[e, t, q, 1] * cy
                    if v > top:
                        top = v
                        arg = q
                best_p[e, t, k] = arg
                value[e, t, k] = top
    for a in range(g):
        for t in range(f):
            for k in range(d):
                who = members[a, 0]
                for slot in range(1, m):
                    e = members[a, slot]
                    if value[e, t, k] > value[who, t, k]:
                        who = e
                q = best_p[who, t, k]
                out[a, t, k, 0] = pts[who, t, q, 0]
                out[a, t, k, 1] = pts[who, t, q, 1]


_supports: Callable[..., None] | None
try:  # numba compiles the kernel on first use (cached on disk); numpy otherwise
    import numba

    _supports = numba.njit(cache=True, nogil=True)(_support_kernel)
except ImportError:  # pragma: no cover - numba is a dependency; kept for bare installs
    _supports = None


def _directions(n_dirs: int) -> np.ndarray:
    th = np.arange(n_dirs) * (2.0 * np.pi / n_dirs)
    return np.stack([np.cos(th), np.sin(th)])  # (2, D)


def group_support_hulls(points_m: np.ndarray, members: np.ndarray, n_dirs: int = 64
                        ) -> np.ndarray:
    """:func:`support_hulls` of groups of entities' point sets, at every frame.

    The extreme point of a group in a direction is the extreme one of its members' extreme
    points, so the work is one pass per entity and one per group (not per group x points).

    Parameters
    ----------
    points_m : (n, F, P, 2) each entity's points (its egg) at F frames (m).
    members : (G, m) entity indices of each group; pad a small group by repeating a member.
    n_dirs : number of directions.

    Returns
    -------
    (G, F, n_dirs, 2) polygons (m), as :func:`support_hulls` of each group's points per frame.

    A compiled loop (:func:`_support_kernel`): the same vertices as the vectorised
    :func:`group_support_hulls_numpy` (the reference, used without numba), whose (n, F, D, P)
    temporaries and argmax passes cost ~12 ms a LiDAR step on UNIV, the loop ~2 ms.
    """
    pts = np.ascontiguousarray(points_m, dtype=float)
    idx = np.ascontiguousarray(members, dtype=np.int64)
    if _supports is None:  # pragma: no cover - numba is a dependency
        return group_support_hulls_numpy(pts, idx, n_dirs)
    out = np.empty((idx.shape[0], pts.shape[1], n_dirs, 2))
    _supports(pts, idx, _directions(n_dirs), out)
    return out


def group_support_hulls_numpy(points_m: np.ndarray, members: np.ndarray, n_dirs: int = 64
                              ) -> np.ndarray:
    """:func:`group_support_hulls` in vectorised numpy (the reference; same arguments and
    result)."""
    pts = np.asarray(points_m, dtype=float)
    n, f = pts.shape[:2]
    dirs = _directions(n_dirs)
    proj = np.einsum("nfpc,cd->nfdp", pts, dirs)  # (n, F, D, P), contiguous in P
    best_p = np.argmax(proj, axis=-1)  # (n, F, D)
    value = np.take_along_axis(proj, best_p[..., None], axis=-1)[..., 0]  # (n, F, D)
    best_m = np.argmax(value[members], axis=1)  # (G, F, D): the winning member's slot
    who = np.take_along_axis(members[:, None, None, :], best_m[..., None], axis=-1)[..., 0]
    fi = np.arange(f)[None, :, None]
    return pts[who, fi, best_p[who, fi, np.arange(n_dirs)]]
