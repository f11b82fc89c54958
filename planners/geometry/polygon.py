"""Point-polygon geometry for the MPC cost: signed distances and inside tests.

Polygons are ``(V, 2)`` vertex arrays in metres, in either winding order, implicitly closed
(the last vertex connects to the first). A batch of polygons is padded to a common ``V`` by
repeating a vertex (:func:`planners.geometry.hull.pad_polygons` repeats the last one): a
repeated vertex adds a zero-length edge, which changes neither the distance nor the inside
test, so padded and unpadded polygons give the same answers.

Inside uses the even-odd (crossing-number) rule, so it is right for any simple polygon,
convex or not. The sign convention is negative inside, positive outside, zero on the boundary.
"""

from __future__ import annotations

import numpy as np

Edges = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def _edges(polygons_m: np.ndarray) -> Edges:
    """Edge start ``(ax, ay)`` and vector ``(ex, ey)`` of (..., V, 2) polygons, each (..., V)."""
    a = np.asarray(polygons_m, dtype=float)
    b = np.roll(a, -1, axis=-2)
    ax, ay = a[..., 0], a[..., 1]
    return ax, ay, b[..., 0] - ax, b[..., 1] - ay


def _signed(px: np.ndarray, py: np.ndarray, edges: Edges) -> np.ndarray:
    """Signed distance with the edge axis last; every input broadcasts to (..., V).

    Returns the broadcast shape without the last (edge) axis.
    """
    ax, ay, ex, ey = edges
    wx = px - ax
    wy = py - ay
    len2 = ex * ex + ey * ey
    safe = np.where(len2 > 0.0, len2, 1.0)
    t = np.clip((wx * ex + wy * ey) / safe, 0.0, 1.0)
    dx = wx - t * ex
    dy = wy - t * ey
    dist = np.sqrt((dx * dx + dy * dy).min(axis=-1))
    return np.where(_inside(px, py, edges), -dist, dist)


def _inside(px: np.ndarray, py: np.ndarray, edges: Edges) -> np.ndarray:
    """Even-odd inside test, edge axis last (same broadcasting as :func:`_signed`).

    Counts the edges crossed by a ray from the point towards +x: an edge counts when it
    straddles the point's y and crosses to the right of the point. A zero-length (padding)
    edge never straddles.
    """
    ax, ay, ex, ey = edges
    straddle = (ay > py) != ((ay + ey) > py)
    ey_safe = np.where(straddle, ey, 1.0)
    x_cross = ax + (py - ay) * ex / ey_safe
    return np.count_nonzero(straddle & (px < x_cross), axis=-1) % 2 == 1


def signed_distance(points_m: np.ndarray, polygons_m: np.ndarray) -> np.ndarray:
    """Signed distance from each rollout point at step ``k`` to each polygon at step ``k``.

    Parameters
    ----------
    points_m : (R, K, 2) rollout positions (rollout, step) in metres.
    polygons_m : (K, S, V, 2) the ``S`` shapes at each step ``k``, padded to ``V`` vertices
        by repeated vertices.

    Returns
    -------
    (R, K, S) distance in metres to the nearest edge of each polygon, negative when the point
    is inside. ``S`` may be 0.
    """
    pts = np.asarray(points_m, dtype=float)
    polys = np.asarray(polygons_m, dtype=float)
    R, K = pts.shape[:2]
    if polys.ndim != 4 or polys.shape[0] != K or polys.shape[-1] != 2:
        raise ValueError(
            f"polygons_m must have shape (K={K}, S, V, 2), got {polys.shape} for points "
            f"{pts.shape}"
        )
    S, V = polys.shape[1:3]
    if S == 0 or V == 0:
        return np.full((R, K, S), np.inf)
    ax, ay, ex, ey = _edges(polys)  # each (K, S, V)
    px = pts[:, :, 0][:, :, None, None]  # (R, K, 1, 1)
    py = pts[:, :, 1][:, :, None, None]
    return _signed(px, py, (ax[None], ay[None], ex[None], ey[None]))


def signed_distance_static(points_m: np.ndarray, polygons_m: np.ndarray) -> np.ndarray:
    """Signed distance from every point to every polygon (no time axis).

    Parameters
    ----------
    points_m : (P, 2) points.
    polygons_m : (S, V, 2) polygons, padded by repeated vertices.

    Returns
    -------
    (P, S) signed distance, negative inside.
    """
    pts = np.asarray(points_m, dtype=float).reshape(-1, 2)
    polys = np.asarray(polygons_m, dtype=float)
    return signed_distance(pts[:, None, :], polys[None])[:, 0, :]


def point_in_polygon(points_m: np.ndarray, polygon_m: np.ndarray) -> np.ndarray:
    """Whether each point lies strictly inside one polygon (even-odd rule).

    Parameters
    ----------
    points_m : (..., 2) points.
    polygon_m : (V, 2) polygon vertices (padding by repeated vertices allowed).

    Returns
    -------
    (...) bool; points on the boundary may go either way.
    """
    pts = np.asarray(points_m, dtype=float)
    return _inside(pts[..., 0][..., None], pts[..., 1][..., None], _edges(polygon_m))
