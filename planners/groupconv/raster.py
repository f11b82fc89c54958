"""Group spaces <-> binary images on a fixed grid centred on the group (group-conv).

The grid (:class:`Grid`) is ``size_px`` x ``size_px`` pixels of ``res_m`` metres, centred on a
point (the group's current centre). Row ``i`` and column ``j`` of an image have their pixel
centre at::

    x = cx + (j - (size_px - 1) / 2) * res_m      y = cy + (i - (size_px - 1) / 2) * res_m

(row index grows with +y). The default grid is 80 px at 0.08 m/px, a 6.4 m square
(+-3.2 m): one person's egg (about 0.85 m^2) is ~130 pixels (at 0.1 m/px the round trip of a
single egg can fall just below IoU 0.9), and a group walking at 1.75 m/s moves 1.4 m over the
0.8 s horizon, which stays inside the square for groups up to ~3.5 m across.

* :func:`rasterise` (one compiled scanline pass; :func:`rasterise_numpy`, the vectorised
  reference): a batch of convex polygons -> binary images. A pixel is occupied when its
  centre is inside the polygon.
* :func:`polygons_from_images`: binary (or thresholded) images -> convex polygons in metres: per
  image the occupied row spans (vectorised), their pixel-edge end points, then their convex hull
  (a compiled monotone chain for all images at once; :func:`polygons_from_images_qhull`, one
  scipy Qhull call per image, is the reference it is tested against). The edge points make
  the reconstruction unbiased along the rows (the true boundary lies anywhere between the last
  occupied and the first free centre); the round trip polygon -> image -> polygon keeps IoU
  >= 0.9 for every hull the ``hull`` representation builds (tested).
* :func:`support_hulls`: convex hulls of many point sets at once (vectorised): the points
  extreme in each of ``n_dirs`` directions, in direction order; used for the planner's past
  hulls, where one Qhull call per group and step would cost more than the model.
* :func:`iou` : intersection over union of convex polygons, computed on a fine raster of this
  module (default 0.02 m/px, 4x finer than the model's grid).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from planners.errors import ConfigError
from planners.geometry.hull import convex_hull_space, pad_polygons

__all__ = ["Grid", "group_support_hulls", "group_support_hulls_numpy", "iou",
           "polygons_from_images", "polygons_from_images_qhull", "rasterise", "rasterise_numpy",
           "row_spans", "support_hulls"]


@dataclass(frozen=True)
class Grid:
    """A square pixel grid: ``size_px`` pixels per side, ``res_m`` metres per pixel."""

    size_px: int = 80
    res_m: float = 0.08

    def __post_init__(self) -> None:
        if self.size_px < 4 or not self.res_m > 0:
            raise ConfigError(f"grid needs size_px >= 4 and res_m > 0, got {self}")

    @property
    def half_width_m(self) -> float:
        """Distance from the centre to the grid's outer edge (m)."""
        return 0.5 * self.size_px * self.res_m

    def offsets_m(self) -> np.ndarray:
        """(size_px,) pixel-centre offsets from the grid centre along x (columns) or y (rows)."""
        return (np.arange(self.size_px) - 0.5 * (self.size_px - 1)) * self.res_m


def _scanline_kernel(rel: np.ndarray, offsets: np.ndarray, img: np.ndarray
                     ) -> None:  # pragma: no cover - compiled by numba; tested against numpy
    """:func:`rasterise_numpy`'s scanline pass as loops, the same float operations.

    ``rel``: (N, V, 2) polygons relative to their grid centres; ``offsets``: (S,) pixel-centre
    offsets; ``img``: (N, S, S) bool output, all False on entry.
    """
    n, nv = rel.shape[0], rel.shape[1]
    s = offsets.shape[0]
    lo = np.empty(s)
    hi = np.empty(s)
    for k in range(n):
        lo[:] = np.inf
        hi[:] = -np.inf
        for v in range(nv):
            ax = rel[k, v, 0]
            ay = rel[k, v, 1]
            bx = rel[k, (v + 1) % nv, 0]
            by = rel[k, (v + 1) % nv, 1]
            for i in range(s):
                y = offsets[i]
                if (ay > y) != (by > y):  # the edge crosses the row's centre line
                    x = ax + (y - ay) / (by - ay) * (bx - ax)
                    lo[i] = min(lo[i], x)
                    hi[i] = max(hi[i], x)
        for i in range(s):
            if lo[i] <= hi[i]:
                for j in range(s):
                    img[k, i, j] = offsets[j] >= lo[i] and offsets[j] <= hi[i]


_scanlines: Callable[..., None] | None
try:  # numba compiles the kernel on first use (cached on disk); numpy otherwise
    import numba

    _scanlines = numba.njit(cache=True, nogil=True)(_scanline_kernel)
except ImportError:  # pragma: no cover - numba is a dependency; kept for bare installs
    _scanlines = None


def _relative(polygons_m: np.ndarray, centres_m: np.ndarray) -> tuple[np.ndarray, tuple]:
    """(..., V, 2) polygons, (..., 2) centres -> (N, V, 2) polygons relative to their centres
    (contiguous), and the leading shape (...)."""
    polys = np.asarray(polygons_m, dtype=float)
    rel = polys - np.asarray(centres_m, dtype=float)[..., None, :]
    return np.ascontiguousarray(rel.reshape(-1, polys.shape[-2], 2)), polys.shape[:-2]


def rasterise(polygons_m: np.ndarray, centres_m: np.ndarray, grid: Grid) -> np.ndarray:
    """Binary images of convex polygons, each on the grid centred on its centre.

    Parameters
    ----------
    polygons_m : (..., V, 2) convex polygons in metres, either winding, implicitly closed;
        padding by repeated vertices (zero-length edges) is allowed.
    centres_m : (..., 2) grid centre of each polygon (m), broadcasting with ``polygons_m``'s
        leading axes.
    grid : the pixel grid.

    Returns
    -------
    (..., size_px, size_px) bool, True where the pixel centre is inside (rows: +y, cols: +x).
    Parts of a polygon outside the grid are cut off.

    A compiled loop over polygons, edges and rows (:func:`_scanline_kernel`): the same pixels
    as the vectorised :func:`rasterise_numpy` (the reference, used without numba), whose
    (N, V, H) temporaries cost ~15 ms for a UNIV step's 136 images of 64-vertex hulls, the
    loop ~1 ms.
    """
    if _scanlines is None:  # pragma: no cover - numba is a dependency
        return rasterise_numpy(polygons_m, centres_m, grid)
    rel, lead = _relative(polygons_m, centres_m)
    img = np.zeros((rel.shape[0], grid.size_px, grid.size_px), dtype=bool)
    _scanlines(rel, grid.offsets_m(), img)
    return img.reshape(*lead, grid.size_px, grid.size_px)


def rasterise_numpy(polygons_m: np.ndarray, centres_m: np.ndarray, grid: Grid) -> np.ndarray:
    """:func:`rasterise` in vectorised numpy, one scanline pass for the whole batch (the
    reference; same arguments and result)."""
    rel, lead = _relative(polygons_m, centres_m)
    ys = grid.offsets_m()  # (H,) = (W,)
    a = rel[:, :, None, :]  # (N, V, 1, 2)
    b = np.roll(rel, -1, axis=1)[:, :, None, :]
    ay, by = a[..., 1], b[..., 1]
    straddle = (ay > ys) != (by > ys)  # (N, V, H): the edge crosses the row's centre line
    dy = np.where(straddle, by - ay, 1.0)
    x_cross = a[..., 0] + (ys - ay) / dy * (b[..., 0] - a[..., 0])
    lo = np.where(straddle, x_cross, np.inf).min(axis=1)  # (N, H)
    hi = np.where(straddle, x_cross, -np.inf).max(axis=1)
    xs = ys
    img = (xs >= lo[..., None]) & (xs <= hi[..., None])  # (N, H, W)
    return img.reshape(*lead, grid.size_px, grid.size_px)


def row_spans(images: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each row's first and last occupied column (vectorised).

    Parameters
    ----------
    images : (N, H, W) bool.

    Returns
    -------
    rows_any : (N, H) bool, True where the row has an occupied pixel.
    first, last : (N, H) int64 column of the row's first and last occupied pixel (0 and
        W - 1 where the row is empty: read them only where ``rows_any``).
    """
    img = np.asarray(images, dtype=bool)
    w = img.shape[2]
    rows_any = np.any(img, axis=2)
    first = np.argmax(img, axis=2)
    last = w - 1 - np.argmax(img[:, :, ::-1], axis=2)
    return rows_any, first, last


def _span_hull_kernel(img: np.ndarray, off: np.ndarray, half: float, out: np.ndarray,
                      counts: np.ndarray
                      ) -> None:  # pragma: no cover - compiled by numba; tested against Qhull
    """Convex hull of each image's span end points (Andrew's monotone chain), into ``out``.

    ``img``: (N, H, W) bool images; each row's span runs from its first to its last occupied
    pixel.
    The points (span ends at their rows' centre lines, the bottom and top rows' spans at
    their outer edges) come row by row, each row's left end before its right one: already
    sorted by (y, x), so the monotone chain needs no sort. Orientation tests run on the
    points' exact integer coordinates in half pixels (x: 2 col -+ 1, y: 2 row or 2 row -+ 1),
    so collinear points are dropped exactly; the vertices written are the same floats
    (``off[col] -+ half``, ``off[row]``, ``off[row] -+ half``) the Qhull path builds.
    ``out``: (N, 2 H + 4, 2), counter-clockwise from the lowest-left point; ``counts``: (N,)
    vertices written (0 for an empty image).
    """
    n, h, w = img.shape
    first = np.empty(h, np.int64)  # -1: an empty row
    last = np.empty(h, np.int64)
    ix = np.empty(2 * h + 4, np.int64)
    iy = np.empty(2 * h + 4, np.int64)
    fx = np.empty(2 * h + 4)
    fy = np.empty(2 * h + 4)
    chain = np.empty(2 * h + 5, np.int64)
    for k in range(n):
        bottom = -1
        top = -1
        for r in range(h):
            first[r] = -1
            for j in range(w):
                if img[k, r, j]:
                    first[r] = j
                    break
            if first[r] < 0:
                continue
            for j in range(w - 1, -1, -1):
                if img[k, r, j]:
                    last[r] = j
                    break
            if bottom < 0:
                bottom = r
            top = r
        if bottom < 0:
            counts[k] = 0
            continue
        m = 0
        for r in range(bottom - 1, top + 2):  # bottom's outer edge, the rows, top's outer edge
            row = bottom if r < bottom else (top if r > top else r)
            if first[row] < 0:
                continue
            if r < bottom:
                y2 = 2 * row - 1
                y = off[row] - half
            elif r > top:
                y2 = 2 * row + 1
                y = off[row] + half
            else:
                y2 = 2 * row
                y = off[row]
            a = first[row]
            b = last[row]
            ix[m] = 2 * a - 1
            iy[m] = y2
            fx[m] = off[a] - half
            fy[m] = y
            ix[m + 1] = 2 * b + 1
            iy[m + 1] = y2
            fx[m + 1] = off[b] + half
            fy[m + 1] = y
            m += 2
        t = 0
        for i in range(m):  # the right-hand chain, bottom to top
            while t >= 2 and ((ix[chain[t - 1]] - ix[chain[t - 2]]) * (iy[i] - iy[chain[t - 2]])
                              - (iy[chain[t - 1]] - iy[chain[t - 2]])
                              * (ix[i] - ix[chain[t - 2]])) <= 0:
                t -= 1
            chain[t] = i
            t += 1
        lower = t + 1
        for i in range(m - 2, -1, -1):  # the left-hand chain, top to bottom
            while t >= lower and ((ix[chain[t - 1]] - ix[chain[t - 2]])
                                  * (iy[i] - iy[chain[t - 2]])
                                  - (iy[chain[t - 1]] - iy[chain[t - 2]])
                                  * (ix[i] - ix[chain[t - 2]])) <= 0:
                t -= 1
            chain[t] = i
            t += 1
        t -= 1  # the chain ends where it started
        for v in range(t):
            out[k, v, 0] = fx[chain[v]]
            out[k, v, 1] = fy[chain[v]]
        counts[k] = t


_span_hulls: Callable[..., None] | None
try:  # numba compiles the kernel on first use (cached on disk); Qhull per image otherwise
    import numba

    _span_hulls = numba.njit(cache=True, nogil=True)(_span_hull_kernel)
except ImportError:  # pragma: no cover - numba is a dependency; kept for bare installs
    _span_hulls = None


def polygons_from_images(
    images: np.ndarray, centres_m: np.ndarray, grid: Grid, n_vertices: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Convex polygons (m) of the occupied pixels of each image.

    Parameters
    ----------
    images : (N, size_px, size_px) bool occupancy (threshold probabilities before).
    centres_m : (N, 2) grid centre of each image (m).
    grid : the pixel grid the images are on.
    n_vertices : padded vertex count V (default: the longest hull).

    Returns
    -------
    polygons_m : (N, V, 2) counter-clockwise convex hulls of the occupied pixels' row spans
        (each span from the left edge of its first pixel to the right edge of its last, at the
        row's centre line, plus the top and bottom rows' spans at their outer edges), padded by
        repeating the last vertex; an empty image gives V copies of its centre.
    occupied : (N,) bool, False for an empty image.

    All images in one pass: a compiled monotone chain over the span ends, which come sorted
    by row (:func:`_span_hull_kernel`; a hand-written hull because Qhull, one call per image,
    cost ~0.3 ms an image, 40 ms a UNIV step). The polygons are those of
    :func:`polygons_from_images_qhull` (the reference, used without numba): the same
    vertices, but from the lowest-left one and without the points Qhull may keep on an edge.
    """
    img: np.ndarray = np.asarray(images, dtype=bool)
    n, h, w = img.shape
    if (h, w) != (grid.size_px, grid.size_px):
        raise ConfigError(f"images are {h}x{w} px, the grid is {grid.size_px} px")
    if _span_hulls is None:  # pragma: no cover - numba is a dependency
        return polygons_from_images_qhull(img, centres_m, grid, n_vertices)
    centres = np.asarray(centres_m, dtype=float).reshape(n, 2)
    verts = np.zeros((n, 2 * h + 4, 2))
    counts = np.zeros(n, np.int64)
    _span_hulls(np.ascontiguousarray(img), grid.offsets_m(), 0.5 * grid.res_m, verts, counts)
    occupied = counts > 0
    longest = int(np.maximum(counts, 1).max(initial=0))
    v = longest if n_vertices is None else int(n_vertices)
    if v < longest:
        raise ValueError(f"n_vertices={v} is shorter than the longest polygon ({longest})")
    # pad by repeating each polygon's last vertex (an empty image's one vertex: 0, the centre)
    idx = np.minimum(np.arange(v)[None, :], np.maximum(counts, 1)[:, None] - 1)  # (N, V)
    verts = np.take_along_axis(verts, idx[..., None], axis=1)
    return verts + centres[:, None, :], occupied


def polygons_from_images_qhull(
    images: np.ndarray, centres_m: np.ndarray, grid: Grid, n_vertices: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`polygons_from_images` with one Qhull call per image (the reference)."""
    img: np.ndarray = np.asarray(images, dtype=bool)
    n, h, w = img.shape
    if (h, w) != (grid.size_px, grid.size_px):
        raise ConfigError(f"images are {h}x{w} px, the grid is {grid.size_px} px")
    centres = np.asarray(centres_m, dtype=float).reshape(n, 2)
    off = grid.offsets_m()
    half = 0.5 * grid.res_m
    rows_any, first, last = row_spans(img)
    left = off[first] - half  # (N, H), valid where rows_any
    right = off[last] + half
    occupied = np.any(rows_any, axis=1)
    top = h - 1 - np.argmax(rows_any[:, ::-1], axis=1)
    bottom = np.argmax(rows_any, axis=1)
    polys: list[np.ndarray] = []
    for k in range(n):
        if not occupied[k]:
            polys.append(centres[k][None])
            continue
        r = np.flatnonzero(rows_any[k])
        ends = [(left[k, r], off[r]), (right[k, r], off[r])]
        for row, dy in ((top[k], half), (bottom[k], -half)):
            ends.append((np.array([left[k, row], right[k, row]]), np.full(2, off[row] + dy)))
        pts = np.concatenate([np.stack(e, axis=1) for e in ends])
        polys.append(convex_hull_space(pts) + centres[k])
    return pad_polygons(polys, n_vertices), occupied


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
