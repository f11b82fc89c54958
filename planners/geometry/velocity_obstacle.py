"""Velocity obstacles: which robot velocities collide with people within a time horizon.

Pure vectorised numpy functions; positions in metres, velocities in m/s, times in seconds.
A robot at ``p`` with velocity ``v`` and a person at ``q`` with velocity ``u``, both moving at
constant velocity, are ``|d - w t|`` apart at time ``t`` with ``d = q - p`` (the person
relative to the robot) and ``w = v - u`` (the robot relative to the person). They *collide*
when that distance is under the combined radius ``R`` (robot radius + person radius +
margin). The (truncated) velocity obstacle of the person is the set of ``v`` whose time to
collision is under the horizon ``T``.

A person already closer than ``R`` (an overlap at ``t = 0``) blocks exactly the velocities
that close the distance (``d . w > 0``): time to collision 0 for those, infinite for the
others, so the robot may always back away.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "candidate_velocities",
    "choose_velocity",
    "earliest_collision",
    "time_to_collision",
]


def time_to_collision(rel_pos_m: np.ndarray, rel_vel_mps: np.ndarray,
                      radius_m: float | np.ndarray) -> np.ndarray:
    """First time at which two discs moving at constant velocity come closer than ``radius_m``.

    Parameters
    ----------
    rel_pos_m : (..., 2) the person's position relative to the robot, ``d = q - p`` (m).
    rel_vel_mps : (..., 2) the robot's velocity relative to the person, ``w = v - u`` (m/s);
        broadcasts against ``rel_pos_m``.
    radius_m : combined radius ``R`` (m), scalar or broadcasting to ``(...)``.

    Returns
    -------
    (...) seconds: the smallest ``t >= 0`` with ``|d - w t| < R``; ``inf`` if never. Already
    overlapping (``|d| < R``): 0 if the distance is closing (``d . w > 0``), else ``inf``.
    """
    d = np.asarray(rel_pos_m, float)
    w = np.asarray(rel_vel_mps, float)
    a = np.sum(w * w, axis=-1)
    b = np.sum(d * w, axis=-1)
    c = np.sum(d * d, axis=-1) - np.asarray(radius_m, float) ** 2
    disc = b * b - a * c
    # |d - w t|^2 = R^2  <=>  a t^2 - 2 b t + c = 0; the first root (b - sqrt(disc)) / a is > 0
    # when c > 0 (outside) and b > 0 (closing); the paths meet only when disc > 0.
    hit = (c >= 0) & (b > 0) & (disc > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(hit, (b - np.sqrt(np.maximum(disc, 0.0))) / np.where(a > 0, a, 1.0), np.inf)
    inside = c < 0
    return np.where(inside, np.where(b > 0, 0.0, np.inf), t)


def earliest_collision(velocities_mps: np.ndarray, robot_pos_m: np.ndarray,
                       ped_pos_m: np.ndarray, ped_vel_mps: np.ndarray,
                       radius_m: float) -> np.ndarray:
    """Time to the first collision with anyone, per candidate robot velocity.

    Parameters
    ----------
    velocities_mps : (C, 2) candidate robot velocities (world frame, m/s).
    robot_pos_m : (2,) robot position (m).
    ped_pos_m : (P, 2) people's positions (m); P may be 0.
    ped_vel_mps : (P, 2) their velocities (m/s), extrapolated as constant.
    radius_m : combined radius (m).

    Returns
    -------
    (C,) seconds: the minimum over people of :func:`time_to_collision`; ``inf`` with nobody.
    """
    v = np.asarray(velocities_mps, float).reshape(-1, 2)
    pos = np.asarray(ped_pos_m, float).reshape(-1, 2)
    if pos.shape[0] == 0:
        return np.full(v.shape[0], np.inf)
    d = pos - np.asarray(robot_pos_m, float).reshape(1, 2)             # (P, 2)
    w = v[:, None, :] - np.asarray(ped_vel_mps, float).reshape(1, -1, 2)  # (C, P, 2)
    return np.asarray(time_to_collision(d[None, :, :], w, radius_m).min(axis=1))


def candidate_velocities(command_mps: np.ndarray, goal_dir: np.ndarray, v_max_mps: float,
                         n_speeds: int, n_headings: int) -> np.ndarray:
    """The sampled velocities a shield may replace a command with.

    ``n_speeds`` speeds ``v_max k / n_speeds`` (k = 1..n_speeds) times ``n_headings`` headings
    evenly spaced around the command's direction (the goal direction for a command under
    1e-6 m/s), so the command's direction at every lower speed (braking) is a candidate;
    plus zero.

    Parameters
    ----------
    command_mps : (2,) the commanded velocity (m/s).
    goal_dir : (2,) unit vector towards the goal.
    v_max_mps : speed limit (m/s).
    n_speeds, n_headings : grid size (>= 1 each).

    Returns
    -------
    (1 + n_speeds * n_headings, 2) velocities (m/s), zero first, then speed-major.
    """
    u = np.asarray(command_mps, float).reshape(2)
    g = np.asarray(goal_dir, float).reshape(2)
    base = np.arctan2(u[1], u[0]) if np.hypot(*u) > 1e-6 else np.arctan2(g[1], g[0])
    speeds = v_max_mps * np.arange(1, n_speeds + 1) / n_speeds                # (S,)
    angles = base + 2 * np.pi * np.arange(n_headings) / n_headings          # (H,)
    dirs = np.stack([np.cos(angles), np.sin(angles)], axis=-1)              # (H, 2)
    grid = (speeds[:, None, None] * dirs[None, :, :]).reshape(-1, 2)
    return np.vstack([np.zeros((1, 2)), grid])


def choose_velocity(command_mps: np.ndarray, candidates_mps: np.ndarray,
                    ttc_s: np.ndarray, *, horizon_s: float, goal_dir: np.ndarray,
                    tie_tol_mps: float) -> int:
    """Index of the candidate a shield commands instead of a blocked command.

    Admissible: time to collision ``>= horizon_s``. Among those, the one closest to the
    command (Euclidean, m/s); candidates within ``tie_tol_mps`` of the closest distance tie,
    and the tie goes to the most progress towards the goal (``v . goal_dir``). With no
    admissible candidate: the latest collision (largest ``ttc_s``), then the closest.

    Parameters
    ----------
    command_mps : (2,) the blocked command (m/s).
    candidates_mps : (C, 2) candidate velocities (m/s).
    ttc_s : (C,) their times to collision (s), :func:`earliest_collision`.
    horizon_s : the velocity-obstacle horizon ``T`` (s).
    goal_dir : (2,) unit vector towards the goal.
    tie_tol_mps : tie tolerance on the distance to the command (m/s).

    Returns
    -------
    int index into ``candidates_mps``.
    """
    cand = np.asarray(candidates_mps, float).reshape(-1, 2)
    ttc = np.asarray(ttc_s, float).reshape(-1)
    dist = np.hypot(*(cand - np.asarray(command_mps, float).reshape(1, 2)).T)
    ok = ttc >= horizon_s
    if not ok.any():
        latest = ttc >= ttc.max() - 1e-9
        return int(np.flatnonzero(latest)[np.argmin(dist[latest])])
    best = dist[ok].min()
    tied = ok & (dist <= best + tie_tol_mps)
    progress = cand @ np.asarray(goal_dir, float).reshape(2)
    idx = np.flatnonzero(tied)
    return int(idx[np.argmax(progress[idx])])
