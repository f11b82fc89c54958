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

The other directions and measures are modules of their own: images -> polygons
(:mod:`planners.groupconv.polygons`), the support hulls of point sets
(:mod:`planners.groupconv.hulls`) and the IoU of polygons on a fine raster
(:mod:`planners.groupconv.iou`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from planners.errors import ConfigError

__all__ = ["Grid", "rasterise", "rasterise_numpy"]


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
