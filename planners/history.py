"""Track ids and pasts of the entities, for predictors that read a history (Social-GAN)."""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["TrackHistory"]


class TrackHistory:
    """The last ``n_steps`` steps of entity positions by track id, for a predictor's history.

    Pedestrians come with ids. Scan points get them here: each new point is matched to the
    nearest point of the previous step near where it was one step ago (its position minus
    velocity x dt), within ``gate_m``; a match inherits that point's id, a miss starts a new
    track. A past is then looked up by id (NaN where the track did not exist yet).
    """

    def __init__(self, n_steps: int, dt_s: float, gate_m: float) -> None:
        self.n_steps = max(1, int(n_steps))
        self.dt_s = dt_s
        self.gate_m = gate_m
        self._frames: deque[tuple[np.ndarray, np.ndarray]] = deque(maxlen=self.n_steps)
        self._prev: tuple[Any, np.ndarray] | None = None  # (k-d tree, ids) of the last step
        self._next_id = 0
        self._pos = np.zeros((0, 2))
        self._ids = np.zeros(0, dtype=np.int64)

    def _match(self, pos_m: np.ndarray, vel_mps: np.ndarray) -> np.ndarray:
        n = pos_m.shape[0]
        ids = np.arange(self._next_id, self._next_id + n, dtype=np.int64)
        if self._prev is not None and n:
            tree, prev_ids = self._prev
            dist, nn = tree.query(pos_m - vel_mps * self.dt_s, distance_upper_bound=self.gate_m)
            hit = np.isfinite(dist)
            ids[hit] = prev_ids[nn[hit]]
        self._next_id += n
        return ids

    def push(self, pos_m: np.ndarray, vel_mps: np.ndarray, ids: np.ndarray | None = None) -> None:
        """Add the current step's entities ((n, 2) positions and velocities, optional (n,) ids).

        Call once per step, before :meth:`window`.
        """
        pos = np.asarray(pos_m, float).reshape(-1, 2)
        if ids is None:
            ids = self._match(pos, np.asarray(vel_mps, float).reshape(-1, 2))
            self._prev = (cKDTree(pos), ids) if pos.shape[0] else None
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        order = np.argsort(ids, kind="stable")
        self._frames.append((pos[order], ids[order]))
        self._pos, self._ids = pos, ids

    def window(self, idx: np.ndarray) -> np.ndarray:
        """(T, n_steps, 2) pasts, oldest first, of the current step's entities ``idx``."""
        H = self.n_steps
        out = np.full((idx.size, H, 2), np.nan)
        if idx.size == 0:
            return out
        want = self._ids[idx]
        for j, (pos, ids) in enumerate(reversed(self._frames)):
            if ids.size == 0:
                continue
            at = np.minimum(np.searchsorted(ids, want), ids.size - 1)
            hit = ids[at] == want
            out[hit, H - 1 - j] = pos[at[hit]]
        out[:, H - 1] = self._pos[idx]  # exact even when two points share a track
        return out
