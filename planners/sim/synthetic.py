"""A seeded synthetic crowd: groups walking with and across a flow through ``[-3, 3]^2``.

Used where the ETH/UCY data is absent (tests, CI, the demo) and as a controlled scene.
Groups of 1-4 people arrive as a Poisson process. A group walks in a straight line along
+-x (the flow) or +-y (across it) through the region, from ``half_length_m`` before the
centre to ``half_length_m`` after it, at one speed drawn from [0.8, 1.5] m/s. Members walk
side by side, 0.6-1.2 m apart, each with a small lateral sway (a sinusoid of a few
centimetres, period 1-2 s) and a small along-track offset. Pedestrians do not avoid each
other (this is replayed data; the online mode steers them with ORCA).
"""

from __future__ import annotations

import numpy as np

from planners.errors import ConfigError
from planners.types import Trajectories

_DIRECTIONS = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])


def synthetic_scene(
    seed: int = 0,
    *,
    duration_s: float = 120.0,
    dt_s: float = 0.1,
    group_rate_hz: float = 0.55,
    flow_share: float = 0.6,
    half_length_m: float = 12.0,
    lane_half_width_m: float = 2.5,
    speed_range_mps: tuple[float, float] = (0.8, 1.5),
    spacing_range_m: tuple[float, float] = (0.6, 1.2),
    max_group_size: int = 4,
    name: str = "synthetic",
) -> Trajectories:
    """Generate the synthetic scene.

    Parameters
    ----------
    seed : seed of ``np.random.default_rng``; the same seed gives identical arrays.
    duration_s : length of the scene; frames ``0 .. duration_s / dt_s - 1``.
    dt_s : time step (0.1 s as the benchmark).
    group_rate_hz : mean arrivals of groups per second (Poisson). Groups also arrive before
        ``t = 0`` so the region is populated from the first frame.
    flow_share : share of groups walking along x (the rest walk along y).
    half_length_m : a group starts and ends this far from the centre along its direction.
    lane_half_width_m : lateral offsets of group centres are uniform in +- this.
    speed_range_mps : group speed range.
    spacing_range_m : distance between neighbouring members.
    max_group_size : groups have 1..this members (uniform).
    name : ``Trajectories.scene``.

    Returns
    -------
    :class:`Trajectories` sorted by ``(frame, ped_id)``; velocities are the exact derivative
    of the generated motion.
    """
    if duration_s <= 0 or dt_s <= 0 or group_rate_hz <= 0 or half_length_m <= 0:
        raise ConfigError("duration_s, dt_s, group_rate_hz, half_length_m must be positive")
    if not 0.0 <= flow_share <= 1.0 or max_group_size < 1:
        raise ConfigError("flow_share must be in [0, 1] and max_group_size >= 1")
    rng = np.random.default_rng(seed)
    v_lo, v_hi = speed_range_mps
    walk_max_s = 2.0 * half_length_m / v_lo
    # Poisson arrivals over [-walk_max_s, duration_s).
    span = duration_s + walk_max_s
    n_groups = int(rng.poisson(group_rate_hz * span))
    t0 = np.sort(rng.uniform(-walk_max_s, duration_s, n_groups))
    along_x = rng.random(n_groups) < flow_share
    sign = rng.random(n_groups) < 0.5
    dir_idx = np.where(along_x, np.where(sign, 0, 1), np.where(sign, 2, 3))
    direction = _DIRECTIONS[dir_idx]  # (G, 2)
    perp = np.c_[-direction[:, 1], direction[:, 0]]  # (G, 2), left of the walking direction
    speed = rng.uniform(v_lo, v_hi, n_groups)
    lateral = rng.uniform(-lane_half_width_m, lane_half_width_m, n_groups)
    size = rng.integers(1, max_group_size + 1, n_groups)

    # Members: lateral offset within the group (side by side, centred), sway, along offset.
    g_of = np.repeat(np.arange(n_groups), size)  # (P,) group of each pedestrian
    n_peds = g_of.size
    gaps = rng.uniform(*spacing_range_m, n_peds)
    first = np.r_[0, np.cumsum(size)[:-1]]
    gaps[first] = 0.0  # the first member of each group has no left neighbour
    offsets = np.cumsum(gaps)
    offsets -= np.repeat(offsets[first], size)  # restart at 0 per group
    offsets -= np.repeat(np.add.reduceat(offsets, first) / size, size)  # centre the group
    sway_amp = rng.uniform(0.02, 0.06, n_peds)
    sway_w = 2.0 * np.pi / rng.uniform(1.0, 2.0, n_peds)
    sway_phase = rng.uniform(0.0, 2.0 * np.pi, n_peds)
    along = rng.normal(0.0, 0.1, n_peds)

    # Frames of each pedestrian on the grid, clipped to the scene.
    n_frames = int(round(duration_s / dt_s))
    walk_s = 2.0 * half_length_m / speed[g_of]
    k0 = np.maximum(np.ceil(t0[g_of] / dt_s), 0).astype(np.int64)
    k1 = np.minimum(np.floor((t0[g_of] + walk_s) / dt_s), n_frames - 1).astype(np.int64)
    keep = k1 >= k0
    ped_idx = np.flatnonzero(keep)
    counts = (k1 - k0 + 1)[keep]
    rows = np.repeat(ped_idx, counts)
    frame = np.repeat(k0[keep], counts) + (
        np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    )
    g = g_of[rows]
    tau = frame * dt_s - t0[g]  # time since the group started
    s_along = -half_length_m + speed[g] * tau + along[rows]
    s_lat = lateral[g] + offsets[rows] + sway_amp[rows] * np.sin(sway_w[rows] * tau
                                                                 + sway_phase[rows])
    pos = direction[g] * s_along[:, None] + perp[g] * s_lat[:, None]
    v_lat = sway_amp[rows] * sway_w[rows] * np.cos(sway_w[rows] * tau + sway_phase[rows])
    vel = direction[g] * speed[g][:, None] + perp[g] * v_lat[:, None]
    ped_id = rows.astype(np.int64) + 1
    order = np.lexsort((ped_id, frame))
    return Trajectories(
        scene=name,
        dt_s=float(dt_s),
        frame=frame[order].astype(np.int64),
        ped_id=ped_id[order],
        pos_m=pos[order],
        vel_mps=vel[order],
    )
