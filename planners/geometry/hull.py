"""Convex-hull group spaces (G-MPC) and padding of variable-length polygons.

Polygons are ``(v, 2)`` vertex arrays in metres, counter-clockwise, not closed (the last
vertex joins the first). A padded batch ``(S, V, 2)`` repeats each polygon's last vertex up to
``V``; the repeated vertices are zero-length edges, which the signed distance of
:mod:`planners.geometry.polygon` ignores.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.spatial import ConvexHull, QhullError

_COLLINEAR_TOL_M = 1e-9


def _segment_polygon(points: np.ndarray) -> np.ndarray:
    """Degenerate hull of (near-)collinear points: ``[a, b, b]`` for the extreme points."""
    centre = points.mean(axis=0)
    centred = points - centre
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    t = centred @ vt[0]
    a, b = points[np.argmin(t)], points[np.argmax(t)]
    return np.stack([a, b, b])


def convex_hull_space(points_m: np.ndarray) -> np.ndarray:
    """Counter-clockwise convex hull of a point set, always a valid polygon of >= 3 vertices.

    Degenerate inputs give degenerate but valid polygons: one distinct point ``p`` gives
    ``[p, p, p]``; (near-)collinear points give the segment between the two extremes as
    ``[a, b, b]`` (its repeated vertex is a zero-length edge).

    Parameters
    ----------
    points_m : (m, 2) points, metres, m >= 1.

    Returns
    -------
    (h, 2) hull vertices, counter-clockwise, h >= 3, metres.
    """
    pts = np.asarray(points_m, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] == 0:
        raise ValueError(f"points_m must have shape (m, 2) with m >= 1, got {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise ValueError("points_m must be finite")
    if pts.shape[0] >= 3:
        try:
            hull = ConvexHull(pts)
        except QhullError:  # all points (nearly) on one line or at one place
            hull = None
        if hull is not None and hull.volume > _COLLINEAR_TOL_M**2:
            # scipy lists 2-D hull vertices counter-clockwise.
            return pts[hull.vertices]
    span = pts.max(axis=0) - pts.min(axis=0)
    if float(np.hypot(*span)) <= _COLLINEAR_TOL_M:
        return np.repeat(pts[:1], 3, axis=0)
    return _segment_polygon(pts)


def pad_polygons(polygons: Sequence[np.ndarray], n_vertices: int | None = None) -> np.ndarray:
    """Stack variable-length polygons into one array by repeating each one's last vertex.

    Parameters
    ----------
    polygons : S arrays of shape (v_i, 2), v_i >= 1, metres.
    n_vertices : V, the padded length; default ``max(v_i)`` (0 for no polygons). Must be at
        least ``max(v_i)``.

    Returns
    -------
    (S, V, 2) padded polygons, metres.
    """
    polys = [np.asarray(p, dtype=float) for p in polygons]
    for i, p in enumerate(polys):
        if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] == 0:
            raise ValueError(f"polygon {i} must have shape (v, 2) with v >= 1, got {p.shape}")
    longest = max((p.shape[0] for p in polys), default=0)
    v = longest if n_vertices is None else int(n_vertices)
    if v < longest:
        raise ValueError(f"n_vertices={v} is shorter than the longest polygon ({longest})")
    out = np.empty((len(polys), v, 2))
    for i, p in enumerate(polys):
        k = p.shape[0]
        out[i, :k] = p
        out[i, k:] = p[-1]
    return out


def group_hull_spaces(
    point_sets: Sequence[np.ndarray] | np.ndarray, n_vertices: int | None = None
) -> np.ndarray:
    """Convex hull of each point set (e.g. a group's egg boundaries), padded into one array.

    Parameters
    ----------
    point_sets : S arrays of shape (m_i, 2) (a list, or an (S, m, 2) array), metres; for a
        group, the concatenated egg boundaries of its members.
    n_vertices : padded length V, as in :func:`pad_polygons`.

    Returns
    -------
    (S, V, 2) counter-clockwise hulls padded by repeating their last vertex, metres.
    """
    sets = list(point_sets)
    return pad_polygons([convex_hull_space(np.reshape(s, (-1, 2))) for s in sets], n_vertices)
