"""Egg-shaped personal space of a pedestrian or scan point (G-MPC's proxemics model).

The space is a pair of half-ellipses joined at the entity's side axis: a long one in front
(semi-axis ``sigma_f``) and a short one behind (``sigma_r``), both ``sigma_s`` wide, with
``sigma_f = max(0.5, |v|)``, ``sigma_s = 2/3 sigma_f`` and ``sigma_r = 1/2 sigma_f``. At angle
``theta`` from the heading the radius is

    d(theta) = max(0.5, sqrt(c / (cos^2 theta / (2 a) + sin^2 theta / (2 b))))

with ``(a, b) = (sigma_f, sigma_s)`` for the front half (theta in [-90, 90) deg) and
``(sigma_r, sigma_s)`` for the rear half, ``c`` the size constant (0.35; UNIV 0.25), then
``d = max(d - offset, 1e-4)`` (offset 0.5 m for LiDAR points, else 0). REFERENCE.md §1.3.
"""

from __future__ import annotations

import numpy as np

MIN_RADIUS_M = 0.5
"""Floor of the radius before the offset is subtracted."""

MIN_SPACE_M = 1e-4
"""Floor of the radius after the offset is subtracted."""


def personal_space(
    theta_rad: np.ndarray | float,
    speed_mps: np.ndarray | float,
    size_const: float = 0.35,
    offset_m: float = 0.0,
) -> np.ndarray:
    """Radius of the egg-shaped personal space at angle ``theta_rad`` from the heading.

    Parameters
    ----------
    theta_rad : (...) angle from the entity's heading, radians, any range (wrapped to
        [-pi, pi)); the front half is theta in [-pi/2, pi/2).
    speed_mps : (...) speed ``|v|`` in m/s (its sign is ignored); broadcasts with ``theta_rad``.
    size_const : the model's size constant ``c`` (0.35; 0.25 for UNIV).
    offset_m : subtracted from the radius (0.5 m for LiDAR points, else 0).

    Returns
    -------
    (...) radius in metres (broadcast shape of the inputs), at least ``1e-4``.
    """
    theta = np.asarray(theta_rad, dtype=float)
    sigma_f = np.maximum(MIN_RADIUS_M, np.abs(np.asarray(speed_mps, dtype=float)))
    sigma_s = sigma_f * (2.0 / 3.0)
    sigma_r = sigma_f * 0.5
    wrapped = (theta + np.pi) % (2.0 * np.pi) - np.pi
    front = (wrapped >= -np.pi / 2) & (wrapped < np.pi / 2)
    a = np.where(front, sigma_f, sigma_r)
    cos2 = np.cos(theta) ** 2
    sin2 = 1.0 - cos2
    radius = np.sqrt(size_const / (cos2 / (2.0 * a) + sin2 / (2.0 * sigma_s)))
    radius = np.maximum(MIN_RADIUS_M, radius)
    return np.maximum(radius - offset_m, MIN_SPACE_M)


def egg_angles(n_points: int = 20) -> np.ndarray:
    """The ``n_points`` sampling angles relative to the heading, ``-pi + 2 pi k / n`` (n,)."""
    if n_points < 3:
        raise ValueError(f"n_points must be at least 3, got {n_points}")
    return -np.pi + 2.0 * np.pi * np.arange(n_points) / n_points


def egg_offsets(
    vel_mps: np.ndarray,
    n_points: int = 20,
    size_const: float = 0.35,
    offset_m: float = 0.0,
) -> np.ndarray:
    """Boundary points of the personal space relative to the entity: (..., 2) velocities (m/s)
    -> (..., n_points, 2) offsets (m). :func:`egg_boundary` adds them to the positions; an
    entity that keeps its velocity keeps these offsets wherever it is forecast to be."""
    vel = np.asarray(vel_mps, dtype=float)
    speed = np.hypot(vel[..., 0], vel[..., 1])
    heading = np.arctan2(vel[..., 1], vel[..., 0])
    rel = egg_angles(n_points)
    radius = personal_space(rel, speed[..., None], size_const, offset_m)  # (..., n)
    world = heading[..., None] + rel
    return np.stack([radius * np.cos(world), radius * np.sin(world)], axis=-1)


def egg_boundary(
    pos_m: np.ndarray,
    vel_mps: np.ndarray,
    n_points: int = 20,
    size_const: float = 0.35,
    offset_m: float = 0.0,
) -> np.ndarray:
    """Boundary points of the personal space of each entity, in the world frame.

    The heading is the velocity direction, ``atan2(vy, vx)``; an entity standing exactly
    still (zero velocity) faces +x (heading 0). Points are sampled at the angles of
    :func:`egg_angles` (starting behind the entity, counter-clockwise), so each boundary is a
    counter-clockwise polygon.

    Parameters
    ----------
    pos_m : (..., 2) entity positions, metres.
    vel_mps : (..., 2) entity velocities, m/s (broadcasts with ``pos_m``; the offsets of
        :func:`egg_offsets` are computed on its own shape, then added).
    n_points : number of boundary points (20 in the paper).
    size_const, offset_m : as in :func:`personal_space`.

    Returns
    -------
    (..., n_points, 2) boundary points, metres.
    """
    pos = np.asarray(pos_m, dtype=float)
    offsets = egg_offsets(vel_mps, n_points, size_const, offset_m)
    return pos[..., None, :] + offsets
