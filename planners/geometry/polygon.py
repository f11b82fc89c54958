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

import math
from typing import Any

import numpy as np

from planners.geometry.arrays import kernel_array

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


def _checked(points_m: np.ndarray, polygons_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R, K, 2) points and (K, S, V, 2) polygons as contiguous writable float arrays
    (:func:`~planners.geometry.arrays.kernel_array`), shapes checked."""
    pts = kernel_array(points_m)
    polys = kernel_array(polygons_m)
    if pts.ndim != 3 or pts.shape[-1] != 2:
        raise ValueError(f"points_m must have shape (R, K, 2), got {pts.shape}")
    K = pts.shape[1]
    if polys.ndim != 4 or polys.shape[0] != K or polys.shape[-1] != 2:
        raise ValueError(
            f"polygons_m must have shape (K={K}, S, V, 2), got {polys.shape} for points "
            f"{pts.shape}"
        )
    return pts, polys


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
    pts, polys = _checked(points_m, polygons_m)
    R, K = pts.shape[:2]
    S, V = polys.shape[1:3]
    if S == 0 or V == 0:
        return np.full((R, K, S), np.inf)
    ax, ay, ex, ey = _edges(polys)  # each (K, S, V)
    px = pts[:, :, 0][:, :, None, None]  # (R, K, 1, 1)
    py = pts[:, :, 1][:, :, None, None]
    return _signed(px, py, (ax[None], ay[None], ex[None], ey[None]))


def _signed_rows(px: np.ndarray, py: np.ndarray, edges: Edges, maybe_in: np.ndarray) -> np.ndarray:
    """Signed distance of point ``i`` to polygon ``i`` (rows), edge axis last.

    px, py : (N, 1); edges : four (N, V) arrays; maybe_in : (N,) rows that need the inside
    test (the others are known to be outside). Returns (N,).
    """
    ax, ay, ex, ey = edges
    wx = px - ax
    wy = py - ay
    len2 = ex * ex + ey * ey
    t = np.clip((wx * ex + wy * ey) / np.where(len2 > 0.0, len2, 1.0), 0.0, 1.0)
    dx = wx - t * ex
    dy = wy - t * ey
    dist = np.sqrt((dx * dx + dy * dy).min(axis=-1))
    rows = np.flatnonzero(maybe_in)
    if rows.size:
        sub = (ax[rows], ay[rows], ex[rows], ey[rows])
        inside = _inside(px[rows], py[rows], sub)
        dist[rows[inside]] *= -1.0
    return dist


def nearest_signed_distance_numpy(points_m: np.ndarray, polygons_m: np.ndarray) -> np.ndarray:
    """The numpy implementation of :func:`nearest_signed_distance` (no numba needed).

    Equal to ``signed_distance(points_m, polygons_m).min(axis=2)``, computed without the full
    (R, K, S, V) work: each shape is bounded by the disc around its vertex mean ``m`` through
    its farthest vertex (radius ``r``), so ``D >= |p - m| - r`` and a point farther than ``r``
    from ``m`` is outside. For every point the exact distance to the shape with the smallest
    lower bound is computed first; then only the shapes whose lower bound is below that
    distance are computed exactly. Exact, not an approximation: a skipped shape is farther
    than one already computed and cannot contain the point. Arguments and result as in
    :func:`nearest_signed_distance`.
    """
    pts, polys = _checked(points_m, polygons_m)
    R, K = pts.shape[:2]
    S, V = polys.shape[1:3]
    if S == 0 or V == 0:
        return np.full((R, K), np.inf)
    centre = polys.mean(axis=2)  # (K, S, 2)
    radius = np.sqrt(((polys - centre[:, :, None, :]) ** 2).sum(axis=-1)).max(axis=-1)  # (K, S)
    dx = pts[:, :, None, 0] - centre[None, :, :, 0]
    dy = pts[:, :, None, 1] - centre[None, :, :, 1]
    dc = np.sqrt(dx * dx + dy * dy)  # (R, K, S)
    lower = dc - radius[None]  # (R, K, S)
    ax, ay, ex, ey = _edges(polys)  # each (K, S, V)
    # pass 1: the shape with the smallest lower bound, for every point
    s0 = np.argmin(lower, axis=2).ravel()  # (R*K,)
    k0 = np.tile(np.arange(K), R)
    flat = pts.reshape(-1, 2)
    lower_flat = lower.reshape(R * K, S)
    best = _signed_rows(
        flat[:, :1],
        flat[:, 1:],
        (ax[k0, s0], ay[k0, s0], ex[k0, s0], ey[k0, s0]),
        lower_flat[np.arange(R * K), s0] <= 0.0,
    )
    # pass 2: the shapes that could still be nearer
    cand = lower_flat < best[:, None]
    cand[np.arange(R * K), s0] = False
    p_i, s_i = np.nonzero(cand)
    if p_i.size:
        k_i = k0[p_i]
        d = _signed_rows(
            flat[p_i, :1],
            flat[p_i, 1:],
            (ax[k_i, s_i], ay[k_i, s_i], ex[k_i, s_i], ey[k_i, s_i]),
            lower_flat[p_i, s_i] <= 0.0,
        )
        np.minimum.at(best, p_i, d)
    return best.reshape(R, K)


def _edge_signed_kernel(
    px: float, py: float, poly: np.ndarray, V: int
) -> float:  # pragma: no cover - compiled by numba (inlined into the kernel below)
    """Signed distance from one point to the first ``V`` vertices of a polygon (scalar loop for
    numba): the padding after them, repeats of vertex ``V - 1``, adds only zero-length edges."""
    d2 = np.inf
    crossings = 0
    for v in range(V):
        ax = poly[v, 0]
        ay = poly[v, 1]
        w = v + 1 if v + 1 < V else 0
        ex = poly[w, 0] - ax
        ey = poly[w, 1] - ay
        wx = px - ax
        wy = py - ay
        len2 = ex * ex + ey * ey
        t = 0.0
        if len2 > 0.0:
            t = min(1.0, max(0.0, (wx * ex + wy * ey) / len2))
        dx = wx - t * ex
        dy = wy - t * ey
        d2 = min(d2, dx * dx + dy * dy)
        if (ay > py) != (ay + ey > py) and px < ax + (py - ay) * ex / ey:
            crossings += 1
    d = math.sqrt(d2)
    return -d if crossings % 2 == 1 else d


def _nearest_kernel(
    pts: np.ndarray, polys: np.ndarray, centre: np.ndarray, radius: np.ndarray, nv: np.ndarray
) -> np.ndarray:  # pragma: no cover - compiled by numba; the numpy twin is tested against it
    R, K = pts.shape[0], pts.shape[1]
    S = polys.shape[1]
    out = np.empty((R, K))
    for k in range(K):
        # a uniform grid of the shape centres (about one shape per cell); a point visits the
        # cells in square rings around its own, and stops once a ring is farther than the
        # bound: ring ``rho`` is at least ``(rho - 1) h`` from the point
        cx = centre[k, :, 0]
        cy = centre[k, :, 1]
        # the grid covers the shapes and the points, so every point lies inside it
        x0 = min(cx.min(), pts[:, k, 0].min())
        y0 = min(cy.min(), pts[:, k, 1].min())
        x1 = max(cx.max(), pts[:, k, 0].max())
        y1 = max(cy.max(), pts[:, k, 1].max())
        h = max(max(x1 - x0, y1 - y0) / max(1.0, math.sqrt(S)), 0.05)
        nx = int((x1 - x0) / h) + 1
        ny = int((y1 - y0) / h) + 1
        cell = ((cy - y0) / h).astype(np.int64) * nx + ((cx - x0) / h).astype(np.int64)
        order = np.argsort(cell)
        first_in = np.searchsorted(cell[order], np.arange(nx * ny + 1))
        r_max = radius[k].max()
        for r in range(R):
            px = pts[r, k, 0]
            py = pts[r, k, 1]
            ix = int(math.floor((px - x0) / h))
            iy = int(math.floor((py - y0) / h))
            rho_end = max(abs(ix), abs(ix - nx + 1), abs(iy), abs(iy - ny + 1))
            best = np.inf
            nearest = order[0]
            for phase in range(2):
                # phase 0: bounds only, the shape with the smallest |p - m| - r_s, found within
                # the smallest |p - m| + r_s; phase 1: exact distances where the bound is below
                # the best distance so far, starting from that shape's exact distance
                bound = np.inf
                lowest = np.inf
                if phase == 1:
                    best = _edge_signed(px, py, polys[k, nearest], nv[k, nearest])
                for rho in range(rho_end + 1):
                    limit = bound if phase == 0 else best
                    if (rho - 1) * h - r_max >= limit:
                        break
                    for dy in range(-rho, rho + 1):
                        gy = iy + dy
                        if gy < 0 or gy >= ny:
                            continue
                        step = 1 if abs(dy) == rho else 2 * rho
                        dx = -rho
                        while dx <= rho:
                            gx = ix + dx
                            dx += step
                            if gx < 0 or gx >= nx:
                                continue
                            c = gy * nx + gx
                            for t in range(first_in[c], first_in[c + 1]):
                                s = order[t]
                                ex = px - cx[s]
                                ey = py - cy[s]
                                if phase == 0:
                                    dc = math.sqrt(ex * ex + ey * ey)
                                    bound = min(bound, dc + radius[k, s])
                                    if dc - radius[k, s] < lowest:
                                        lowest = dc - radius[k, s]
                                        nearest = s
                                else:
                                    reach = best + radius[k, s]
                                    if s != nearest and reach > 0.0 and (
                                        ex * ex + ey * ey < reach * reach
                                    ):
                                        best = min(best, _edge_signed(px, py, polys[k, s],
                                                                      nv[k, s]))
            out[r, k] = best
    return out


def _nearest_few_kernel(
    pts: np.ndarray, polys: np.ndarray, centre: np.ndarray, radius: np.ndarray, nv: np.ndarray
) -> np.ndarray:  # pragma: no cover - compiled by numba; tested against the full distances
    """:func:`_nearest_kernel` without the grid, for a few shapes (up to ``_FEW_SHAPES``): every
    shape's bound is looked at, the exact distance computed for the one with the smallest lower
    bound and then for those whose bound is still below the best distance (the same values)."""
    R, K = pts.shape[0], pts.shape[1]
    S = polys.shape[1]
    out = np.empty((R, K))
    for k in range(K):
        for r in range(R):
            px = pts[r, k, 0]
            py = pts[r, k, 1]
            lowest = np.inf
            nearest = 0
            for s in range(S):
                ex = px - centre[k, s, 0]
                ey = py - centre[k, s, 1]
                low = math.sqrt(ex * ex + ey * ey) - radius[k, s]
                if low < lowest:
                    lowest = low
                    nearest = s
            best = _edge_signed(px, py, polys[k, nearest], nv[k, nearest])
            for s in range(S):
                if s == nearest:
                    continue
                ex = px - centre[k, s, 0]
                ey = py - centre[k, s, 1]
                reach = best + radius[k, s]
                if reach > 0.0 and ex * ex + ey * ey < reach * reach:
                    best = min(best, _edge_signed(px, py, polys[k, s], nv[k, s]))
            out[r, k] = best
    return out


_FEW_SHAPES = 32
"""Up to this many shapes per step the nearest-shape search scans them all (no grid)."""


def _bounds_kernel(
    polys: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # pragma: no cover
    """Vertex mean (K, S, 2), farthest-vertex radius (K, S) and the number of vertices before
    the padding (K, S) (repeats of the last vertex) of (K, S, V, 2) polygons."""
    K, S, V = polys.shape[0], polys.shape[1], polys.shape[2]
    centre = np.empty((K, S, 2))
    radius = np.empty((K, S))
    nv = np.empty((K, S), dtype=np.int64)
    for k in range(K):
        for s in range(S):
            n = V
            while n > 1 and polys[k, s, n - 2, 0] == polys[k, s, V - 1, 0] and (
                polys[k, s, n - 2, 1] == polys[k, s, V - 1, 1]
            ):
                n -= 1
            nv[k, s] = n
            mx = 0.0
            my = 0.0
            for v in range(V):
                mx += polys[k, s, v, 0]
                my += polys[k, s, v, 1]
            mx /= V
            my /= V
            r2 = 0.0
            for v in range(V):
                dx = polys[k, s, v, 0] - mx
                dy = polys[k, s, v, 1] - my
                r2 = max(r2, dx * dx + dy * dy)
            centre[k, s, 0] = mx
            centre[k, s, 1] = my
            radius[k, s] = math.sqrt(r2)
    return centre, radius, nv


_nearest_compiled: Any
_nearest_few_compiled: Any
_bounds_compiled: Any
try:  # numba compiles the kernel on first use (cached on disk); numpy is the fallback
    import numba

    _edge_signed = numba.njit(cache=True, nogil=True, inline="always")(_edge_signed_kernel)
    _nearest_compiled = numba.njit(cache=True, nogil=True)(_nearest_kernel)
    _nearest_few_compiled = numba.njit(cache=True, nogil=True)(_nearest_few_kernel)
    _bounds_compiled = numba.njit(cache=True, nogil=True)(_bounds_kernel)
except ImportError:  # pragma: no cover - numba is a dependency; kept for bare installs
    _nearest_compiled = None
    _nearest_few_compiled = None
    _bounds_compiled = None


def nearest_signed_distance(points_m: np.ndarray, polygons_m: np.ndarray) -> np.ndarray:
    """Signed distance from each rollout point at step ``k`` to the nearest shape at step ``k``.

    Equal to ``signed_distance(points_m, polygons_m).min(axis=2)``. Each shape is bounded by
    the disc around its vertex mean through its farthest vertex; a shape whose disc is farther
    than the best distance found so far is skipped (it can neither be nearer nor contain the
    point), so the work is close to (R, K, S) instead of (R, K, S, V). Runs a numba kernel
    when numba is installed, else :func:`nearest_signed_distance_numpy` (same numbers).

    Parameters
    ----------
    points_m : (R, K, 2) rollout positions (m).
    polygons_m : (K, S, V, 2) shapes per step, padded by repeated vertices.

    Returns
    -------
    (R, K) signed distance (m) to the nearest shape, negative inside; ``inf`` when S = 0.
    """
    if _nearest_compiled is None:
        return nearest_signed_distance_numpy(points_m, polygons_m)
    pts, polys = _checked(points_m, polygons_m)
    R, K = pts.shape[:2]
    if polys.shape[1] == 0 or polys.shape[2] == 0:
        return np.full((R, K), np.inf)
    centre, radius, nv = _bounds_compiled(polys)
    keep = _reachable(pts, centre, radius)
    if not keep.all():
        polys = np.ascontiguousarray(polys[:, keep])
        centre = np.ascontiguousarray(centre[:, keep])
        radius = np.ascontiguousarray(radius[:, keep])
        nv = np.ascontiguousarray(nv[:, keep])
    if polys.shape[1] <= _FEW_SHAPES:
        return _nearest_few_compiled(pts, polys, centre, radius, nv)
    return _nearest_compiled(pts, polys, centre, radius, nv)


def _reachable(pts: np.ndarray, centre: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """(S,) shapes that can be the nearest one of some point at some step.

    At step k all points lie in the disc ``(c_k, rho_k)``; shape s is at least
    ``|c_k - m_s| - r_s - rho_k`` and some shape at most ``min |c_k - m_s| + r_s + rho_k`` from
    every point, so a shape whose lower bound exceeds that at every step is never the nearest.
    """
    c = pts.mean(axis=0)  # (K, 2)
    rho = np.sqrt(((pts - c[None]) ** 2).sum(axis=-1)).max(axis=0)  # (K,)
    d = np.sqrt(((centre - c[:, None, :]) ** 2).sum(axis=-1))  # (K, S)
    upper = (d + radius).min(axis=1) + 2.0 * rho  # (K,)
    return ((d - radius) <= upper[:, None]).any(axis=0)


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
