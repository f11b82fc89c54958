"""Trajectory predictors: the prediction stage of the planner pipeline.

Every predictor implements :class:`TrajectoryPredictor`: it takes the recent positions of ``n``
tracked entities (pedestrians, scan points, or the key members of groups) and returns their
future positions. The oracles here are the paper's simple ones:

* :class:`NoPrediction` (``*-nopred``): everyone stays where they were last seen.
* :class:`ConstantVelocity` (``*-linear``): everyone keeps their last velocity.
* :func:`shift_shapes` (``group-linear``): a whole group space moves rigidly with the group's
  mean velocity.

Social-GAN (``*-sgan``) lives in :mod:`planners.sgan` and implements the same protocol.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from planners.errors import ConfigError


@runtime_checkable
class TrajectoryPredictor(Protocol):
    """Predicts future positions from a fixed-length history.

    Attributes
    ----------
    history_steps : how many past steps (including the current one) the predictor reads; the
        pipeline keeps at least this many per entity.
    """

    history_steps: int

    def predict(self, history_m: np.ndarray, *, dt_s: float, horizon: int) -> np.ndarray:
        """Future positions of every entity.

        Parameters
        ----------
        history_m : (n, H, 2) positions in metres at ``dt_s`` spacing, oldest first, the last
            entry being the current position. NaN where a track is not known yet (a newly seen
            entity has NaN in its oldest rows); the predictor pads such rows itself. ``H`` may
            differ from ``history_steps`` (longer: the predictor reads the newest rows).
        dt_s : time between history rows and between predicted rows (s).
        horizon : number of future steps.

        Returns
        -------
        (n, horizon, 2) positions at ``t + dt_s * (1..horizon)``.
        """
        ...


def _check_history(history_m: np.ndarray, horizon: int) -> np.ndarray:
    h = np.asarray(history_m, dtype=float)
    if h.ndim != 3 or h.shape[2] != 2 or h.shape[1] < 1:
        raise ValueError(f"history_m must have shape (n, H>=1, 2), got {h.shape}")
    if horizon < 1:
        raise ConfigError(f"horizon must be >= 1, got {horizon}")
    return h


def last_known(history_m: np.ndarray) -> np.ndarray:
    """Newest non-NaN position of each track.

    Parameters
    ----------
    history_m : (n, H, 2) positions, oldest first, NaN where unknown.

    Returns
    -------
    (n, 2) last known position (NaN for a track with no known row).
    """
    h = np.asarray(history_m, dtype=float)
    n, H, _ = h.shape
    known = ~np.isnan(h).any(axis=2)  # (n, H)
    # index of the last known row: H-1 - argmax over the reversed mask
    idx = H - 1 - np.argmax(known[:, ::-1], axis=1)
    out = h[np.arange(n), idx]
    out[~known.any(axis=1)] = np.nan
    return out


def finite_difference_velocity(history_m: np.ndarray, dt_s: float) -> np.ndarray:
    """Velocity from the last two rows of each track; zero where either row is unknown.

    Parameters
    ----------
    history_m : (n, H, 2) positions at ``dt_s`` spacing, oldest first.
    dt_s : row spacing (s).

    Returns
    -------
    (n, 2) velocity in m/s.
    """
    h = np.asarray(history_m, dtype=float)
    if h.shape[1] < 2:
        return np.zeros((h.shape[0], 2))
    v = (h[:, -1] - h[:, -2]) / dt_s
    return np.where(np.isnan(v), 0.0, v)


def extrapolate(pos_m: np.ndarray, vel_mps: np.ndarray, *, dt_s: float, horizon: int) -> np.ndarray:
    """Constant-velocity future positions.

    Parameters
    ----------
    pos_m : (..., 2) current positions.
    vel_mps : (..., 2) velocities.
    dt_s, horizon : step (s) and number of steps.

    Returns
    -------
    (..., horizon, 2) positions at ``t + dt_s * (1..horizon)``.
    """
    steps = dt_s * np.arange(1, horizon + 1, dtype=float)  # (K,)
    pos = np.asarray(pos_m, float)[..., None, :]
    vel = np.asarray(vel_mps, float)[..., None, :]
    return pos + vel * steps[:, None]


class NoPrediction:
    """Everyone stays at their last known position (the ``*-nopred`` oracle)."""

    history_steps = 1

    def predict(self, history_m: np.ndarray, *, dt_s: float, horizon: int) -> np.ndarray:
        h = _check_history(history_m, horizon)
        last = last_known(h)
        return np.repeat(last[:, None, :], horizon, axis=1)


class ConstantVelocity:
    """Everyone keeps their current velocity (the ``*-linear`` oracle).

    The velocity is ``velocity_mps`` when the caller has one (the perception stage's estimate,
    as in the paper), else the finite difference of the last two history rows (zero for a
    track seen only once).
    """

    history_steps = 2

    def predict(
        self,
        history_m: np.ndarray,
        *,
        dt_s: float,
        horizon: int,
        velocity_mps: np.ndarray | None = None,
    ) -> np.ndarray:
        h = _check_history(history_m, horizon)
        vel = (
            finite_difference_velocity(h, dt_s)
            if velocity_mps is None
            else np.asarray(velocity_mps, float).reshape(h.shape[0], 2)
        )
        return extrapolate(last_known(h), vel, dt_s=dt_s, horizon=horizon)


def group_mean_velocity(vel_mps: np.ndarray, labels: np.ndarray, n_groups: int) -> np.ndarray:
    """Mean member velocity of each group.

    Parameters
    ----------
    vel_mps : (n, 2) member velocities.
    labels : (n,) group index in ``0..n_groups-1`` of each member.
    n_groups : number of groups.

    Returns
    -------
    (n_groups, 2) mean velocity (zero for an empty group).
    """
    labels = np.asarray(labels, dtype=np.int64)
    sums = np.zeros((n_groups, 2))
    np.add.at(sums, labels, np.asarray(vel_mps, float))
    counts = np.bincount(labels, minlength=n_groups).astype(float)
    return sums / np.maximum(counts, 1.0)[:, None]


def shift_shapes(
    shapes_m: np.ndarray, vel_mps: np.ndarray, *, dt_s: float, horizon: int
) -> np.ndarray:
    """Move each shape rigidly at its velocity (the ``group-linear`` oracle).

    Parameters
    ----------
    shapes_m : (S, V, 2) polygons now.
    vel_mps : (S, 2) velocity of each shape (the group's mean member velocity).
    dt_s, horizon : step (s) and number of steps.

    Returns
    -------
    (horizon, S, V, 2) the polygons at ``t + dt_s * (1..horizon)``.
    """
    shapes = np.asarray(shapes_m, float)
    steps = dt_s * np.arange(1, horizon + 1, dtype=float)  # (K,)
    disp = steps[:, None, None] * np.asarray(vel_mps, float)[None, :, :]  # (K, S, 2)
    return shapes[None, :, :, :] + disp[:, :, None, :]
