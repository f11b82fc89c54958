"""Binary (or thresholded) images on a :class:`~planners.groupconv.raster.Grid` -> convex
polygons in metres (group-conv's image-to-polygon direction).

* :func:`polygons_from_images`: per image the occupied row spans (vectorised,
  :func:`row_spans`), their pixel-edge end points, then their convex hull (a compiled monotone
  chain for all images at once; :func:`polygons_from_images_qhull`, one scipy Qhull call per
  image, is the reference it is tested against). The edge points make the reconstruction
  unbiased along the rows (the true boundary lies anywhere between the last occupied and the
  first free centre); the round trip polygon -> image -> polygon keeps IoU >= 0.9 for every
  hull the ``hull`` representation builds (tested).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from planners.errors import ConfigError
from planners.geometry.hull import convex_hull_space, pad_polygons
from planners.groupconv.raster import Grid

__all__ = ["polygons_from_images", "polygons_from_images_qhull", "row_spans"]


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
