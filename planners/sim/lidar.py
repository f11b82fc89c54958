"""Simulated 2D LiDAR: pedestrians as circles, the first hit along each ray.

The scanner sits at the robot position and casts ``round(360 / resolution_deg)`` rays at
world-frame angles ``k * resolution_deg`` (k = 0, 1, ...; counter-clockwise from +x). The scan is
360 degrees, so a rotating scanner would only shift the ray angles by a constant; we keep them in
the world frame. Each ray reports the *first* intersection with a pedestrian circle at a positive
distance ``0 < t <= max_range_m`` along the ray; a ray with no such hit gives no point.

Unlike the paper's reference code (REFERENCE.md section 4), rays are half-lines: a circle behind
the robot is never returned by a ray pointing away from it.

Robot inside a circle (centre distance < radius, which is already a collision unless the
pedestrian just appeared): every ray leaves that circle, so each ray's first boundary hit is the
exit point ``t = tc + sqrt(disc)``. The scan is then a ring around the robot that occludes
everything farther away: the sensor is blinded by the person standing on it, which is what a
real scanner would report, and it keeps the rule "first boundary crossing along t > 0" without
special cases.

Algorithm (vectorised, no loop over rays): a circle at distance D > r and bearing b covers the
rays with angles in ``[b - asin(r / D), b + asin(r / D)]``. We list, for every circle, the ray
indices of that interval widened by one ray on each side (the exact ray-circle test decides the
edges), solve the quadratic only for those (ray, circle) pairs and keep, per ray, the pair of
smallest ``t`` (``np.minimum.at`` into a per-ray array; no sort). For 30 pedestrians a few
metres away that is about a thousand pairs instead of 1,440 x 30.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from planners.errors import ConfigError

__all__ = ["LidarConfig", "n_rays", "ray_angles", "simulate_scan"]


@dataclass(frozen=True)
class LidarConfig:
    """Parameters of the simulated scanner (the paper's defaults).

    Attributes
    ----------
    radius_m : pedestrian circle radius.
    resolution_deg : angle between consecutive rays; must divide 360 degrees.
    noise_m : half-width of the uniform noise added to x and y of every point.
    max_range_m : hits farther than this along the ray give no point.
    """

    radius_m: float = 0.5
    resolution_deg: float = 0.25
    noise_m: float = 0.05
    max_range_m: float = 40.0

    def __post_init__(self) -> None:
        _validate(self.radius_m, self.resolution_deg, self.noise_m, self.max_range_m)

    @property
    def n_rays(self) -> int:
        return n_rays(self.resolution_deg)


def _validate(radius_m: float, resolution_deg: float, noise_m: float, max_range_m: float) -> None:
    if not radius_m > 0:
        raise ConfigError(f"radius_m must be > 0, got {radius_m}")
    if not 0 < resolution_deg <= 360:
        raise ConfigError(f"resolution_deg must be in (0, 360], got {resolution_deg}")
    n = 360.0 / resolution_deg
    if abs(n - round(n)) > 1e-6:
        raise ConfigError(f"resolution_deg must divide 360, got {resolution_deg}")
    if not noise_m >= 0:
        raise ConfigError(f"noise_m must be >= 0, got {noise_m}")
    if not max_range_m > 0:
        raise ConfigError(f"max_range_m must be > 0, got {max_range_m}")


def n_rays(resolution_deg: float) -> int:
    """Number of rays of a 360-degree scan at ``resolution_deg``."""
    return round(360.0 / resolution_deg)


def ray_angles(resolution_deg: float = 0.25) -> np.ndarray:
    """World-frame ray angles ``(n_rays,)`` in radians: ``k * resolution``, k = 0..n_rays-1."""
    return np.arange(n_rays(resolution_deg)) * (2.0 * np.pi / n_rays(resolution_deg))


@functools.lru_cache(maxsize=8)
def _unit_table(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Read-only ``(cos, sin)`` of the ``n`` ray angles."""
    ang = np.arange(n) * (2.0 * np.pi / n)
    c, s = np.cos(ang), np.sin(ang)
    c.flags.writeable = False
    s.flags.writeable = False
    return c, s


def _first_positive_root(tc: np.ndarray, disc: np.ndarray) -> np.ndarray:
    """Smallest root ``t > 0`` of ``t = tc -+ sqrt(disc)`` (inf where none or disc < 0)."""
    root = np.sqrt(np.maximum(disc, 0.0))
    t_near = tc - root
    t_far = tc + root
    t = np.where(t_near > 0, t_near, np.where(t_far > 0, t_far, np.inf))
    return np.where(disc >= 0, t, np.inf)


def _finish(
    origin: np.ndarray,
    *,
    ray_dir: np.ndarray,
    t: np.ndarray,
    hit: np.ndarray,
    noise_m: float,
    rng: np.random.Generator | None,
) -> tuple[np.ndarray, np.ndarray]:
    """Points ``origin + t * dir`` (M, 2) plus noise, and the hit index (M,) int64."""
    pts = origin + t[:, None] * ray_dir
    if rng is not None and noise_m > 0 and pts.shape[0]:
        pts = pts + rng.uniform(-noise_m, noise_m, size=pts.shape)
    return pts, hit.astype(np.int64)


def simulate_scan(  # noqa: PLR0917 (signature fixed by the brief)
    robot_xy: np.ndarray,
    ped_xy: np.ndarray,
    radius_m: float = 0.5,
    resolution_deg: float = 0.25,
    noise_m: float = 0.05,
    max_range_m: float = 40.0,
    rng: np.random.Generator | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """One 360-degree scan of circular pedestrians from ``robot_xy``.

    Parameters
    ----------
    robot_xy : (2,) scanner position, metres.
    ped_xy : (n, 2) pedestrian centres, metres.
    radius_m : circle radius of every pedestrian.
    resolution_deg : angle between rays (1,440 rays at 0.25 deg).
    noise_m : uniform noise in [-noise_m, noise_m] added to x and y of each point.
    max_range_m : maximum hit distance along a ray.
    rng : source of the noise; None gives noise-free points.

    Returns
    -------
    points_m : (M, 2) world coordinates of the hits, ordered by ray index (angle from +x).
    ped_index : (M,) int64 row of ``ped_xy`` that each point hit.
    """
    _validate(radius_m, resolution_deg, noise_m, max_range_m)
    origin = np.asarray(robot_xy, dtype=float).reshape(2)
    centres = np.asarray(ped_xy, dtype=float).reshape(-1, 2)
    n = n_rays(resolution_deg)
    step = 2.0 * np.pi / n
    if centres.shape[0] == 0:
        return np.zeros((0, 2)), np.zeros(0, dtype=np.int64)

    w = centres - origin  # (c, 2) robot -> centre
    dist = np.hypot(w[:, 0], w[:, 1])
    # Circles entirely beyond the range give nothing.
    keep = dist - radius_m <= max_range_m
    idx_c = np.flatnonzero(keep)
    if idx_c.size == 0:
        return np.zeros((0, 2)), np.zeros(0, dtype=np.int64)
    w, dist = w[idx_c], dist[idx_c]

    bearing = np.arctan2(w[:, 1], w[:, 0])
    inside = dist <= radius_m
    half = np.where(inside, np.pi, np.arcsin(np.minimum(radius_m / np.maximum(dist, 1e-300), 1.0)))
    lo = np.floor((bearing - half) / step).astype(np.int64) - 1
    hi = np.ceil((bearing + half) / step).astype(np.int64) + 1
    count = np.minimum(hi - lo + 1, n)
    lo = np.where(count == n, 0, lo)

    # Expand every circle's ray interval into (ray, circle) pairs without a Python loop.
    total = int(count.sum())
    pair_c = np.repeat(np.arange(idx_c.size), count)
    starts = np.cumsum(count) - count
    pair_r = (np.arange(total) - np.repeat(starts, count) + np.repeat(lo, count)) % n

    cos_t, sin_t = _unit_table(n)
    wx, wy = w[pair_c, 0], w[pair_c, 1]
    tc = cos_t[pair_r] * wx + sin_t[pair_r] * wy
    disc = radius_m * radius_m - (dist[pair_c] ** 2 - tc * tc)
    t = _first_positive_root(tc, disc)
    ok = t <= max_range_m
    pair_r, pair_c, t = pair_r[ok], pair_c[ok], t[ok]
    if t.size == 0:
        return np.zeros((0, 2)), np.zeros(0, dtype=np.int64)

    # Per ray, the pair of smallest t (ties: the lowest circle index, as argmin would).
    best = np.full(n, np.inf)
    np.minimum.at(best, pair_r, t)
    win = t == best[pair_r]
    circ_of_ray = np.full(n, idx_c.size, dtype=np.int64)
    np.minimum.at(circ_of_ray, pair_r[win], pair_c[win])
    rays = np.flatnonzero(np.isfinite(best))
    t, circ = best[rays], circ_of_ray[rays]
    ray_dir = np.stack([cos_t[rays], sin_t[rays]], axis=1)
    return _finish(origin, ray_dir=ray_dir, t=t, hit=idx_c[circ], noise_m=noise_m, rng=rng)
