"""Group spaces <-> binary images on a fixed grid centred on the group (group-conv).

The grid (:class:`Grid`) is ``size_px`` x ``size_px`` pixels of ``res_m`` metres, centred on a
point (the group's current centre). Row ``i`` and column ``j`` of an image have their pixel
centre at::

    x = cx + (j - (size_px - 1) / 2) * res_m      y = cy + (i - (size_px - 1) / 2) * res_m

(row index grows with +y). The default grid is 80 px at 0.08 m/px, a 6.4 m square
(+-3.2 m): one person's egg (about 0.85 m^2) is ~130 pixels (at 0.1 m/px the round trip of a
single egg can fall just below IoU 0.9), and a group walking at 1.75 m/s moves 1.4 m over the
0.8 s horizon, which stays inside the square for groups up to ~3.5 m across.

* :func:`rasterise` (pure vectorised numpy, one scanline pass): a batch of convex polygons ->
  binary images. A pixel is occupied when its centre is inside the polygon.
* :func:`polygons_from_images`: binary (or thresholded) images -> convex polygons in metres: per
  image the occupied row spans (vectorised), their pixel-edge end points, then their convex hull
  with scipy's Qhull (:func:`planners.geometry.hull.convex_hull_space`). The edge points make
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

from dataclasses import dataclass

import numpy as np

from planners.errors import ConfigError
from planners.geometry.hull import convex_hull_space, pad_polygons

__all__ = ["Grid", "group_support_hulls", "iou", "polygons_from_images", "rasterise",
           "support_hulls"]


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
    """
    polys = np.asarray(polygons_m, dtype=float)
    lead = polys.shape[:-2]
    rel = polys - np.asarray(centres_m, dtype=float)[..., None, :]
    rel = rel.reshape(-1, polys.shape[-2], 2)  # (N, V, 2)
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
    """
    img: np.ndarray = np.asarray(images, dtype=bool)
    n, h, w = img.shape
    if (h, w) != (grid.size_px, grid.size_px):
        raise ConfigError(f"images are {h}x{w} px, the grid is {grid.size_px} px")
    centres = np.asarray(centres_m, dtype=float).reshape(n, 2)
    off = grid.offsets_m()
    half = 0.5 * grid.res_m
    rows_any = np.any(img, axis=2)  # (N, H)
    left = off[np.argmax(img, axis=2)] - half  # (N, H), valid where rows_any
    right = off[w - 1 - np.argmax(img[:, :, ::-1], axis=2)] + half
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
    th = np.arange(n_dirs) * (2.0 * np.pi / n_dirs)
    dirs = np.stack([np.cos(th), np.sin(th)])  # (2, D)
    best = np.argmax(pts @ dirs, axis=-2)  # (..., D)
    return np.take_along_axis(pts, best[..., None], axis=-2)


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
    """
    pts = np.asarray(points_m, dtype=float)
    n, f = pts.shape[:2]
    th = np.arange(n_dirs) * (2.0 * np.pi / n_dirs)
    dirs = np.stack([np.cos(th), np.sin(th)])  # (2, D)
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
