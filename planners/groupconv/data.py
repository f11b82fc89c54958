"""Training sequences for group-conv: 16 frames of one group's convex-hull space.

From a 10 Hz ETH/UCY scene (:func:`planners.sim.datasets.load_scene`), at every
``stride_frames``-th frame ("now"), the pedestrians present are grouped with the planners'
nested DBSCAN (:class:`planners.grouping.GroupingParams` of the scene, perfect perception).
A group whose members all have a position in each of the 8 frames up to now (0.1 s apart: the
planner's step) and the 8 frames after it gives one sequence of 16 hulls, each the convex hull
of the members' eggs (:class:`planners.layouts.EggSpec` of the scene), in metres relative to
the group's centre now (the members' mean position). History eggs use the finite-difference
velocity of the positions (what the planner has for past frames); future (target) eggs use the
scene's velocities. A sequence is kept only when it fits the grid (:func:`fits_grid`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from planners.config import size_const_for
from planners.geometry.hull import group_hull_spaces
from planners.grouping import GroupingParams, group_labels
from planners.layouts import EggSpec
from planners.types import Trajectories

from .raster import Grid

__all__ = ["HISTORY", "HORIZON", "GroupSequences", "fits_grid", "group_sequences",
           "history_velocities", "scene_egg"]

HISTORY = 8
"""Frames in (the last one is now), 0.1 s apart."""
HORIZON = 8
"""Frames out: the MPC's horizon steps, 0.1 s apart."""


def scene_egg(scene: str, *, offset_m: float = 0.0, n_points: int = 20) -> EggSpec:
    """The egg model of ``scene`` (UNIV 0.25, else 0.35; ``offset_m`` 0.5 for scan points)."""
    return EggSpec(n_points, size_const_for(scene), offset_m)


def history_velocities(past_m: np.ndarray, dt_s: float) -> np.ndarray:
    """Backward finite-difference velocities of pasts.

    Parameters
    ----------
    past_m : (..., H, 2) positions, oldest first, ``dt_s`` apart (m), H >= 2.
    dt_s : spacing (s).

    Returns
    -------
    (..., H, 2) velocities (m/s); the oldest row takes the next one's.
    """
    p = np.asarray(past_m, dtype=float)
    v = np.diff(p, axis=-2) / dt_s
    return np.concatenate([v[..., :1, :], v], axis=-2)


def fits_grid(hull_rel_m: np.ndarray, speed_mps: np.ndarray, grid: Grid, *,
              horizon_s: float) -> np.ndarray:
    """Whether a group's space stays on the grid over the horizon.

    Parameters
    ----------
    hull_rel_m : (N, V, 2) the group's hull now, relative to the grid centre (m).
    speed_mps : (N,) the group's mean speed (m/s).
    grid : the pixel grid.
    horizon_s : forecast span (s).

    Returns
    -------
    (N,) bool: the hull's farthest coordinate plus the distance walked at that speed over the
    horizon stays within the grid's half width.
    """
    reach = np.abs(np.asarray(hull_rel_m, float)).max(axis=(1, 2))
    return reach + np.asarray(speed_mps, float) * horizon_s < grid.half_width_m


@dataclass(frozen=True, eq=False)
class GroupSequences:
    """Hull sequences of groups.

    Attributes
    ----------
    hulls_m : (N, 16, V, 2) float32 hulls relative to ``centre_m``: 8 history frames (the last
        is now), then 8 future frames.
    centre_m : (N, 2) the group's centre now (m, scene frame).
    now_m : (N, V, 2) float32 the hull now with the scene's velocities, relative to
        ``centre_m`` (what ``group-linear`` shifts).
    vel_mps : (N, 2) the group's mean velocity now (m/s).
    scene : (N,) scene name of each sequence.
    frame : (N,) the scene frame of "now".
    """

    hulls_m: np.ndarray
    centre_m: np.ndarray
    now_m: np.ndarray
    vel_mps: np.ndarray
    scene: np.ndarray
    frame: np.ndarray

    def __len__(self) -> int:
        return int(self.hulls_m.shape[0])

    def subset(self, idx: np.ndarray) -> GroupSequences:
        """The sequences ``idx`` (an index array or boolean mask)."""
        return GroupSequences(self.hulls_m[idx], self.centre_m[idx], self.now_m[idx],
                              self.vel_mps[idx], self.scene[idx], self.frame[idx])

    def save(self, path: str | Path) -> Path:
        """Write the arrays to an ``.npz`` file (the folder is created)."""
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(p, hulls_m=self.hulls_m, centre_m=self.centre_m, now_m=self.now_m,
                            vel_mps=self.vel_mps, scene=self.scene.astype(str),
                            frame=self.frame)
        return p

    @staticmethod
    def load(path: str | Path) -> GroupSequences:
        """The sequences :meth:`save` wrote."""
        with np.load(Path(path), allow_pickle=False) as z:
            return GroupSequences(z["hulls_m"], z["centre_m"], z["now_m"], z["vel_mps"],
                                  z["scene"].astype(object), z["frame"])

    @staticmethod
    def concat(parts: list[GroupSequences]) -> GroupSequences:
        """One set of the sequences of ``parts``, padding vertex counts to the longest."""
        v = max(p.hulls_m.shape[2] for p in parts)

        def pad(a: np.ndarray) -> np.ndarray:
            extra = v - a.shape[-2]
            tail = np.repeat(a[..., -1:, :], extra, axis=-2)
            return np.concatenate([a, tail], axis=-2) if extra else a

        return GroupSequences(
            np.concatenate([pad(p.hulls_m) for p in parts]),
            np.concatenate([p.centre_m for p in parts]),
            np.concatenate([pad(p.now_m) for p in parts]),
            np.concatenate([p.vel_mps for p in parts]),
            np.concatenate([p.scene for p in parts]),
            np.concatenate([p.frame for p in parts]),
        )


def group_sequences(
    traj: Trajectories,
    *,
    grid: Grid,
    stride_frames: int = 4,
    egg: EggSpec | None = None,
    grouping: GroupingParams | None = None,
) -> GroupSequences:
    """Every group's 16-frame hull sequence in a 10 Hz scene (see the module docstring).

    Parameters
    ----------
    traj : a scene's tracks at ``dt_s`` = 0.1 s.
    grid : the pixel grid the sequences must fit.
    stride_frames : spacing of the "now" frames.
    egg, grouping : the egg model and grouping thresholds (default: the scene's).

    Returns
    -------
    :class:`GroupSequences`, in order of frame and group.
    """
    egg = egg if egg is not None else scene_egg(traj.scene)
    grouping = grouping if grouping is not None else GroupingParams.for_scene(traj.scene)
    dt = float(traj.dt_s)
    n_ids = int(traj.ped_id.max()) + 1 if traj.ped_id.size else 1
    key = traj.frame * n_ids + traj.ped_id  # sorted: rows are sorted by (frame, ped_id)
    offsets = np.arange(-(HISTORY - 1), HORIZON + 1)  # (16,)
    sets: list[np.ndarray] = []
    now_sets: list[np.ndarray] = []
    centres: list[np.ndarray] = []
    vels: list[np.ndarray] = []
    frames: list[int] = []
    first, last = int(traj.frame.min(initial=0)), int(traj.frame.max(initial=-1))
    for f in range(first + HISTORY - 1, last - HORIZON + 1, stride_frames):
        ids, pos, vel = traj.at(f)
        if ids.size == 0:
            continue
        labels = group_labels(pos, vel, grouping)
        want = (f + offsets)[None, :] * n_ids + ids[:, None]  # (n, 16)
        at = np.minimum(np.searchsorted(key, want), key.size - 1)
        present = (key[at] == want).all(axis=1)  # (n,)
        for g in range(int(labels.max()) + 1):
            members = np.flatnonzero(labels == g)
            if not present[members].all():
                continue
            rows = at[members]  # (m, 16)
            p = traj.pos_m[rows]  # (m, 16, 2)
            centre = p[:, HISTORY - 1].mean(axis=0)
            v_hist = history_velocities(p[:, :HISTORY], dt)
            eggs_h = egg.boundary(p[:, :HISTORY], v_hist)  # (m, 8, P, 2)
            eggs_f = egg.boundary(p[:, HISTORY:], traj.vel_mps[rows[:, HISTORY:]])
            eggs = np.concatenate([eggs_h, eggs_f], axis=1) - centre
            sets.extend(eggs[:, j].reshape(-1, 2) for j in range(HISTORY + HORIZON))
            now_sets.append(egg.boundary(pos[members], vel[members]).reshape(-1, 2) - centre)
            centres.append(centre)
            vels.append(vel[members].mean(axis=0))
            frames.append(f)
    n = len(centres)
    if n == 0:
        empty = np.zeros((0, HISTORY + HORIZON, 3, 2), np.float32)
        return GroupSequences(empty, np.zeros((0, 2)), empty[:, 0], np.zeros((0, 2)),
                              np.zeros(0, dtype=object), np.zeros(0, np.int64))
    hulls = group_hull_spaces(sets).reshape(n, HISTORY + HORIZON, -1, 2)
    now = group_hull_spaces(now_sets)
    v = max(hulls.shape[2], now.shape[1])
    hulls = np.concatenate([hulls, np.repeat(hulls[:, :, -1:], v - hulls.shape[2], axis=2)], 2)
    now = np.concatenate([now, np.repeat(now[:, -1:], v - now.shape[1], axis=1)], 1)
    vel_g = np.array(vels)
    keep = fits_grid(hulls[:, HISTORY - 1], np.hypot(*vel_g.T), grid, horizon_s=HORIZON * dt)
    seqs = GroupSequences(hulls.astype(np.float32), np.array(centres), now.astype(np.float32),
                          vel_g, np.full(n, traj.scene, dtype=object), np.array(frames))
    return seqs.subset(keep)

