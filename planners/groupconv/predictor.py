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
from pathlib import Path
from typing import Any

import numpy as np
import torch
from scipy import ndimage

from planners.errors import DataFileError

from .model import ConvConfig, GroupConvNet
from .raster import Grid, polygons_from_images, rasterise

__all__ = [
    "CHECKPOINT_FORMAT",
    "GroupConvPredictor",
    "cached_net",
    "checkpoint_path",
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


def largest_blobs(images: np.ndarray) -> np.ndarray:
    """Keep only the largest 4-connected blob of each image.

    Parameters
    ----------
    images : (N, H, W) bool.

    Returns
    -------
    (N, H, W) bool (an empty image stays empty).
    """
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
