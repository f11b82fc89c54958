"""The trained group-conv model as a forecaster of group spaces, and its checkpoints.

:class:`GroupConvPredictor` turns each group's 8 past hulls (m) into its 8 future polygons
(m): rasterise on the grid centred on the group's centre now (:mod:`planners.groupconv.raster`),
run the network once for all groups (torch pinned to ``num_threads`` inside the call),
threshold the probabilities, keep each image's largest 4-connected blob (scipy.ndimage, so a
stray pixel cannot inflate the hull) and convert it back to a convex polygon.

Checkpoints: ``planners/checkpoints/group_conv_<scene>.pt`` (held-out scene ``scene``), a dict
``{"format", "config", "state", "meta"}`` read with ``torch.load(weights_only=True)``; a
scene outside the five ETH/UCY scenes uses zara1's (as Social-GAN does).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from scipy import ndimage

from planners.errors import DataFileError

from .model import ConvConfig, GroupConvNet
from .polygons import polygons_from_images
from .raster import Grid, rasterise

__all__ = [
    "CHECKPOINT_FORMAT",
    "GroupConvPredictor",
    "cached_net",
    "checkpoint_path",
    "label_largest_blobs",
    "largest_blobs",
    "load_checkpoint",
    "make_group_conv_predictor",
    "save_checkpoint",
]

CHECKPOINT_FORMAT = "crowdnav-group-conv-1"
_SCENES = ("eth", "hotel", "univ", "zara1", "zara2")
_FALLBACK_SCENE = "zara1"
CHECKPOINT_DIR = Path(__file__).resolve().parents[1] / "checkpoints"


def checkpoint_path(scene: str, directory: str | Path | None = None) -> Path:
    """``<directory>/group_conv_<scene>.pt`` (default ``planners/checkpoints``); a scene
    that is not one of the five ETH/UCY scenes uses zara1's."""
    held = scene if scene in _SCENES else _FALLBACK_SCENE
    return Path(directory if directory is not None else CHECKPOINT_DIR) / f"group_conv_{held}.pt"


def save_checkpoint(path: str | Path, net: GroupConvNet, meta: dict[str, Any]) -> Path:
    """Write ``net`` (weights and config) with ``meta`` (plain values) to ``path``."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().clone() for k, v in net.state_dict().items()}
    torch.save({"format": CHECKPOINT_FORMAT, "config": net.config.as_dict(), "state": state,
                "meta": meta}, p)
    return p


def load_checkpoint(path: str | Path) -> tuple[GroupConvNet, dict[str, Any]]:
    """The network and meta data stored at ``path``.

    Raises
    ------
    DataFileError naming the path when the file is missing, unreadable or not a group-conv
    checkpoint (with the command that trains one).
    """
    p = Path(path)
    if not p.is_file():
        raise DataFileError(p, "group-conv checkpoint not found; train one with `crowdnav train "
                               f"conv --heldout {p.stem.removeprefix('group_conv_')}`")
    try:
        blob = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several types for a foreign or truncated file
        raise DataFileError(p, f"not a readable torch checkpoint ({exc})") from exc
    if not isinstance(blob, dict) or blob.get("format") != CHECKPOINT_FORMAT:
        raise DataFileError(p, f"not a group-conv checkpoint (format {CHECKPOINT_FORMAT!r})")
    net = GroupConvNet(ConvConfig(**blob["config"]))
    net.load_state_dict(blob["state"])
    net.eval()
    return net, dict(blob.get("meta", {}))


@functools.lru_cache(maxsize=16)
def _cached(path: str, mtime_ns: int) -> GroupConvNet:
    return load_checkpoint(path)[0]


def cached_net(path: str | Path) -> GroupConvNet:
    """:func:`load_checkpoint`'s network, loaded once per path and modification time."""
    p = Path(path).resolve()
    if not p.is_file():
        load_checkpoint(p)  # raises the clear error
    return _cached(str(p), p.stat().st_mtime_ns)


def _root(parent: np.ndarray, a: int) -> int:  # pragma: no cover - compiled by numba
    while parent[a] != a:
        a = parent[a]
    return a


def _largest_blob_kernel(img: np.ndarray, out: np.ndarray, scratch: np.ndarray
                         ) -> None:  # pragma: no cover - compiled by numba; tested against scipy
    """Each image's largest 4-connected blob into ``out`` (zeros on entry), by union-find
    over the row runs of pixels.

    Runs are numbered in row-major order and a union keeps the smaller number, so a blob's
    root is its first run: the order scipy numbers blobs in; of blobs of equal size the one
    numbered last is kept, as :func:`label_largest_blobs` does. Two runs of adjacent rows join
    when they share a column. ``scratch``: (5, L) int64, L >= H (W // 2 + 1), the runs' rows,
    column ranges, union-find parents and blob sizes.
    """
    n, h, w = img.shape
    row_of, start, stop, parent, size = scratch[0], scratch[1], scratch[2], scratch[3], scratch[4]
    for k in range(n):
        nr = 0
        prev = 0  # the first run of the row above
        for i in range(h):
            row = nr
            j = 0
            while j < w:
                if img[k, i, j]:
                    row_of[nr] = i
                    start[nr] = j
                    while j < w and img[k, i, j]:
                        j += 1
                    stop[nr] = j
                    parent[nr] = nr
                    nr += 1
                j += 1
            a, b = prev, row  # runs of the row above (a) and of this row (b) that overlap
            while a < row and b < nr:
                if start[a] < stop[b] and start[b] < stop[a]:
                    ra = _root(parent, a)
                    rb = _root(parent, b)
                    if ra < rb:
                        parent[rb] = ra
                    elif rb < ra:
                        parent[ra] = rb
                if stop[a] < stop[b]:
                    a += 1
                else:
                    b += 1
            prev = row
        for r in range(nr):
            size[r] = 0
        for r in range(nr):
            size[_root(parent, r)] += stop[r] - start[r]
        best = -1
        best_size = 0
        for r in range(nr):
            if parent[r] == r and size[r] >= best_size:
                best = r
                best_size = size[r]
        for r in range(nr):
            if _root(parent, r) == best:
                for j in range(start[r], stop[r]):
                    out[k, row_of[r], j] = True


_largest_blobs: Callable[..., None] | None
try:  # numba compiles the kernel on first use (cached on disk); scipy otherwise
    import numba

    _root = numba.njit(cache=True, nogil=True)(_root)
    _largest_blobs = numba.njit(cache=True, nogil=True)(_largest_blob_kernel)
except ImportError:  # pragma: no cover - numba is a dependency; kept for bare installs
    _largest_blobs = None


def largest_blobs(images: np.ndarray) -> np.ndarray:
    """Keep only the largest 4-connected blob of each image.

    A compiled union-find over all images of a call (:func:`_largest_blob_kernel`;
    hand-written because ``scipy.ndimage.label`` plus the bookkeeping of
    :func:`label_largest_blobs`, the reference, cost ~15 ms a UNIV step): the same pixels.

    Parameters
    ----------
    images : (N, H, W) bool.

    Returns
    -------
    (N, H, W) bool (an empty image stays empty).
    """
    img = np.ascontiguousarray(images, dtype=bool)
    if _largest_blobs is None:  # pragma: no cover - numba is a dependency
        return label_largest_blobs(img)
    n, h, w = img.shape
    out = np.zeros_like(img)
    scratch = np.empty((5, h * (w // 2 + 1)), np.int64)
    _largest_blobs(img, out, scratch)
    return out


def label_largest_blobs(images: np.ndarray) -> np.ndarray:
    """:func:`largest_blobs` by labelling every image with ``scipy.ndimage.label`` (the
    reference; same argument and result): one call for the whole batch, with a structure that
    never connects two images."""
    img = np.asarray(images, dtype=bool)
    n = img.shape[0]
    structure = np.zeros((3, 3, 3), dtype=bool)
    structure[1] = ndimage.generate_binary_structure(2, 1)  # never across images
    labels, n_labels = ndimage.label(img, structure=structure)
    if n_labels <= 1:
        return img
    flat = labels.reshape(n, -1)
    sizes = np.bincount(flat.ravel(), minlength=n_labels + 1)
    # labels are numbered in scan order, images first: image k holds the labels after the
    # largest label of the images before it
    upto = np.maximum.accumulate(flat.max(axis=1))  # (N,)
    labs = np.arange(1, n_labels + 1)
    owner = np.searchsorted(upto, labs)  # the image of each label
    order = np.lexsort((sizes[1:], owner))  # by image, then size ascending
    last = np.r_[owner[order][1:] != owner[order][:-1], True]  # each image's largest
    best = np.zeros(n, dtype=np.int64)  # 0: no blob
    best[owner[order[last]]] = labs[order[last]]
    keep = (flat == best[:, None]) & (best > 0)[:, None]
    return keep.reshape(img.shape)


class GroupConvPredictor:
    """Future group spaces from past ones with a trained :class:`GroupConvNet`.

    Parameters
    ----------
    net : the network (shared, not modified; evaluation mode).
    threshold : probability above which a pixel is occupied.
    num_threads : torch threads inside :meth:`probabilities` (1 suits a planner step); None
        leaves torch's setting.
    """

    def __init__(self, net: GroupConvNet, *, threshold: float = 0.5,
                 num_threads: int | None = 1) -> None:
        self.net = net
        self.config = net.config
        self.grid = Grid(net.config.size_px, net.config.res_m)
        self.threshold = float(threshold)
        self.num_threads = num_threads
        self.history_steps = net.config.history
        self.horizon = net.config.horizon

    def probabilities(self, images: np.ndarray) -> np.ndarray:
        """(G, history, S, S) bool past images -> (G, horizon, S, S) float32 probabilities."""
        g = images.shape[0]
        if g == 0:
            s = self.grid.size_px
            return np.zeros((0, self.horizon, s, s), np.float32)
        old = torch.get_num_threads()
        pin = self.num_threads is not None and old != self.num_threads
        if pin:
            torch.set_num_threads(int(self.num_threads))  # type: ignore[arg-type]
        try:
            with torch.inference_mode():
                x = torch.from_numpy(np.ascontiguousarray(images, dtype=np.float32))[:, None]
                return torch.sigmoid(self.net(x))[:, 0].numpy()
        finally:
            if pin:
                torch.set_num_threads(old)

    def forecast(self, past_hulls_m: np.ndarray, centres_m: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
        """Future polygons of every group.

        Parameters
        ----------
        past_hulls_m : (G, history, V, 2) each group's hulls at the last ``history`` planner
            steps, oldest first, the last is now (m, world frame).
        centres_m : (G, 2) grid centres: the groups' centres now (m).

        Returns
        -------
        polygons_m : (horizon, G, V', 2) convex polygons at steps 1..horizon (m).
        occupied : (G, horizon) bool, False where the model drew nothing (the polygon is then
            the centre repeated: the caller decides the fallback).
        """
        past = np.asarray(past_hulls_m, dtype=float)
        centres = np.asarray(centres_m, dtype=float)
        G, K = past.shape[0], self.horizon
        if G == 0:
            return np.zeros((K, 0, 3, 2)), np.zeros((0, K), dtype=bool)
        images = rasterise(past, centres[:, None, :], self.grid)  # (G, H, S, S)
        probs = self.probabilities(images)  # (G, K, S, S)
        occ = largest_blobs((probs > self.threshold).reshape(G * K, *probs.shape[2:]))
        polys, ok = polygons_from_images(occ, np.repeat(centres, K, axis=0), self.grid)
        polys = polys.reshape(G, K, -1, 2).transpose(1, 0, 2, 3)
        return polys, ok.reshape(G, K)


def make_group_conv_predictor(scene: str, *, directory: str | Path | None = None,
                              **kw: Any) -> GroupConvPredictor:
    """The predictor with the checkpoint whose held-out scene is ``scene`` (loaded once)."""
    return GroupConvPredictor(cached_net(checkpoint_path(scene, directory)), **kw)
