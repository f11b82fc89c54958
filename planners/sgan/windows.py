"""Social-GAN data windows: fixed-length track windows grouped into scenes, and model inputs.

Shared by training (:mod:`planners.sgan.train`) and evaluation (:mod:`planners.sgan.evaluate`).
Windows as in Social-GAN: ``obs_len + pred_len`` (8 + 8) consecutive 0.4 s samples; a pedestrian
takes part in a window when it is present in all of its frames; a window with fewer than
``min_peds`` such pedestrians is dropped; windows start at every frame.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from planners.errors import CrowdNavError
from planners.types import Trajectories

__all__ = ["Windows", "load_windows", "make_windows", "to_model_inputs"]


@dataclass(frozen=True)
class Windows:
    """Fixed-length track windows grouped into scenes ("sequences" in Social-GAN).

    Attributes
    ----------
    traj_m : (N, obs_len + pred_len, 2) positions in metres, one row per pedestrian-window.
    seq_start : (S + 1,) int64 offsets: window ``s`` owns rows ``seq_start[s]:seq_start[s+1]``.
    obs_len : observed steps.
    """

    traj_m: np.ndarray
    seq_start: np.ndarray
    obs_len: int

    @property
    def n_seqs(self) -> int:
        return int(self.seq_start.shape[0] - 1)

    @property
    def n_tracks(self) -> int:
        return int(self.traj_m.shape[0])

    def select(self, seqs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rows of windows ``seqs``: ``(traj (n, T, 2), group (n,) index into seqs)``."""
        lo, hi = self.seq_start[seqs], self.seq_start[seqs + 1]
        counts = hi - lo
        group = np.repeat(np.arange(seqs.shape[0]), counts)
        rows = np.repeat(lo - np.cumsum(counts) + counts, counts) + np.arange(counts.sum())
        return self.traj_m[rows], group


def make_windows(
    trajs: Sequence[Trajectories], *, obs_len: int = 8, pred_len: int = 8, min_peds: int = 2
) -> Windows:
    """Cut Social-GAN training windows out of tracks (one ``Trajectories`` per file).

    Frames are the files' sample indices (``frame_id // 10``); a pedestrian belongs to the
    window starting at frame ``f`` when it has a sample at every frame ``f .. f+T-1``.
    """
    seq_len = obs_len + pred_len
    chunks: list[np.ndarray] = []
    sizes: list[int] = []
    for tr in trajs:
        if tr.frame.size == 0:
            continue
        f0 = int(tr.frame.min())
        n_f = int(tr.frame.max()) - f0 + 1
        ids, col = np.unique(tr.ped_id, return_inverse=True)
        dense = np.full((n_f, ids.size, 2), np.nan)
        dense[tr.frame - f0, col] = tr.pos_m
        present = ~np.isnan(dense[..., 0])
        if n_f < seq_len:
            continue
        csum = np.concatenate([np.zeros((1, ids.size), int), np.cumsum(present, axis=0)])
        full = (csum[seq_len:] - csum[:-seq_len]) == seq_len  # (n_f - T + 1, P)
        for f in np.flatnonzero(full.sum(axis=1) >= min_peds):
            peds = np.flatnonzero(full[f])
            chunks.append(dense[f : f + seq_len, peds].transpose(1, 0, 2))
            sizes.append(peds.size)
    if not chunks:
        raise CrowdNavError(
            f"no windows of {seq_len} frames with >= {min_peds} pedestrians in the data"
        )
    traj = np.concatenate(chunks, axis=0)
    start = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    return Windows(traj, start, obs_len)


def load_windows(
    heldout: str, split: str, root: str | Path | None = None, **kw: Any
) -> Windows:
    """Windows of the Social-GAN split ``split`` of held-out scene ``heldout``."""
    from planners.sim.datasets import load_sgan_split

    return make_windows(load_sgan_split(heldout, split, root), **kw)


def to_model_inputs(traj_m: np.ndarray, obs_len: int) -> tuple[torch.Tensor, torch.Tensor,
                                                               torch.Tensor, torch.Tensor]:
    """(n, T, 2) windows -> time-major float32 (obs_rel, obs_last, pred_rel, pred_abs)."""
    t = torch.as_tensor(traj_m, dtype=torch.float32).transpose(0, 1)  # (T, n, 2)
    rel = torch.zeros_like(t)
    rel[1:] = t[1:] - t[:-1]
    return rel[:obs_len], t[obs_len - 1], rel[obs_len:], t[obs_len:]
