"""Group spaces for the MPC: the visible-edge pentagon (edge-MPC) and the convex hull (G-MPC).

Visible edge (REFERENCE.md §1.4). Seen from the robot, a group has three key members: the
closest one, and the leftmost and rightmost by bearing. "Left" is counter-clockwise as seen
from the robot. Bearings are taken relative to the bearing of the closest member, so a group
that straddles the robot's -x axis (bearings near +-pi) is handled; a group must span less than
180 deg around the robot for left and right to mean anything. Around each key member lies its
egg-shaped personal space (:func:`planners.geometry.egg.egg_boundary`); then

- ``p_c`` is the closest member's boundary point nearest the robot,
- ``p_l`` / ``p_r`` are the boundary points of the left / right member with the largest /
  smallest bearing,
- if ``p_c`` coincides with ``p_l`` or ``p_r``, ``p_c`` is the midpoint of ``p_l`` and ``p_r``,
- ``p_lo`` / ``p_ro`` are ``p_l`` / ``p_r`` moved ``offset_m`` (1.0 m) along the normal of
  ``p_l - p_r`` that points away from the robot.

The space is the pentagon ``[p_l, p_c, p_r, p_ro, p_lo]`` (counter-clockwise for a group in
front of the robot). Unlike the reference code, whose two back vertices end up equal
(REFERENCE.md §4), both offset points are kept, so it is a real pentagon.

Prediction: the paper forecasts the edge points ``p_l, p_c, p_r`` and rebuilds the offsets
at each step (:func:`pentagons_from_keypoints`); forecasting the three key *members* instead
and rebuilding their eggs is :func:`pentagons_from_members`. Both take any leading batch
shape, e.g. ``(K, G, 3, 2) -> (K, G, 5, 2)``.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from planners.geometry.arrays import kernel_array
from planners.geometry.egg import egg_boundary, egg_offsets
from planners.geometry.hull import convex_hull_space, pad_polygons

PENTAGON_ORDER: tuple[str, ...] = ("p_l", "p_c", "p_r", "p_ro", "p_lo")
"""Vertex order of a visible-edge pentagon."""

KEY_ORDER: tuple[str, ...] = ("left", "closest", "right")
"""Order of the three key members / edge points on their axis of length 3."""

_COINCIDE_M = 1e-9


def _wrap(angle_rad: np.ndarray) -> np.ndarray:
    """Angles wrapped to [-pi, pi)."""
    return (angle_rad + np.pi) % (2.0 * np.pi) - np.pi


def _bearing(points: np.ndarray, origin: np.ndarray) -> np.ndarray:
    d = points - origin
    return np.arctan2(d[..., 1], d[..., 0])


def group_keypoints(
    robot_xy: np.ndarray,
    pos_m: np.ndarray,
    labels: np.ndarray,
    *,
    prefer: np.ndarray | None = None,
    margin_m: float = 0.0,
) -> np.ndarray:
    """Key members (left, closest, right) of every group, seen from the robot.

    Parameters
    ----------
    robot_xy : (2,) robot position, metres.
    pos_m : (n, 2) entity positions, metres.
    labels : (n,) group labels 0..G-1, every label used (as from
        :func:`planners.grouping.group_labels`).
    prefer : (n,) bool, members to keep as the closest (hysteresis: last step's closest);
        a preferred member no more than ``margin_m`` further than the group's closest member
        is taken as the closest instead.
    margin_m : the hysteresis margin (m).

    Returns
    -------
    (G, 3) int64 member indices ``[i_left, i_closest, i_right]`` per group; the closest is the
    smallest centre distance (or a preferred member within the margin), left / right the
    largest / smallest bearing relative to the closest member's bearing (ties go to the lower
    index).
    """
    pos = np.asarray(pos_m, dtype=float).reshape(-1, 2)
    lab = np.asarray(labels, dtype=np.int64).reshape(-1)
    if lab.shape[0] != pos.shape[0]:
        raise ValueError(f"labels {lab.shape} do not match pos_m {pos.shape}")
    if lab.size == 0:
        return np.zeros((0, 3), dtype=np.int64)
    n_groups = int(lab.max()) + 1
    if lab.min() < 0 or np.unique(lab).size != n_groups:
        raise ValueError("labels must be 0..G-1 with every label used")
    robot = np.asarray(robot_xy, dtype=float).reshape(2)
    dist = np.hypot(*(pos - robot).T)
    firsts = np.arange(n_groups)

    def first_by(key: np.ndarray) -> np.ndarray:
        order = np.lexsort((key, lab))
        return order[np.searchsorted(lab[order], firsts)]

    closest = first_by(dist)
    if prefer is not None and margin_m > 0:
        pref = np.asarray(prefer, dtype=bool).reshape(-1)
        if pref.shape != lab.shape:
            raise ValueError(f"prefer {pref.shape} does not match pos_m {pos.shape}")
        eligible = pref & (dist <= dist[closest][lab] + margin_m)
        if eligible.any():
            closest = first_by(np.where(eligible, dist - (dist.max() + margin_m + 1.0), dist))
    bearing = _bearing(pos, robot)
    rel = _wrap(bearing - bearing[closest][lab])
    return np.stack([first_by(-rel), closest, first_by(rel)], axis=1)


def visible_edge_keypoints(robot_xy: np.ndarray, members_xy: np.ndarray) -> tuple[int, int, int]:
    """Indices ``(i_left, i_closest, i_right)`` of one group's key members.

    Parameters
    ----------
    robot_xy : (2,) robot position, metres.
    members_xy : (m, 2) member positions, metres, m >= 1.

    Returns
    -------
    Member indices into ``members_xy`` (they coincide for a one-member group).
    """
    members = np.asarray(members_xy, dtype=float).reshape(-1, 2)
    if members.shape[0] == 0:
        raise ValueError("a group needs at least one member")
    key = group_keypoints(robot_xy, members, np.zeros(members.shape[0], dtype=np.int64))[0]
    return int(key[0]), int(key[1]), int(key[2])


def edge_points_from_members(
    robot_xy: np.ndarray,
    key_xy: np.ndarray,
    key_vel: np.ndarray,
    *,
    size_const: float = 0.35,
    egg_offset_m: float = 0.0,
    n_points: int = 20,
) -> np.ndarray:
    """Visible-edge points ``[p_l, p_c, p_r]`` from the key members' personal spaces.

    Parameters
    ----------
    robot_xy : (..., 2) robot position, metres (broadcasts with the batch shape).
    key_xy : (..., 3, 2) key member positions in the order (left, closest, right), metres.
    key_vel : (..., 3, 2) their velocities, m/s (heading of the eggs).
    size_const, egg_offset_m, n_points : egg model parameters (c 0.35, UNIV 0.25; egg
        offset 0.5 m for LiDAR points, else 0; 20 boundary points).

    Returns
    -------
    (..., 3, 2) ``[p_l, p_c, p_r]`` in metres, before the midpoint rule.
    """
    key = np.asarray(key_xy, dtype=float)
    if key.shape[-2:] != (3, 2):
        raise ValueError(f"key_xy must have shape (..., 3, 2), got {key.shape}")
    robot = np.asarray(robot_xy, dtype=float)
    # the eggs' shapes depend on the velocities only: on their own (often unbatched) shape
    offsets = egg_offsets(key_vel, n_points, size_const, egg_offset_m)  # (..., 3, n, 2)
    return _edge_points(robot, key, key[..., None, :] + offsets)


def _edge_points(robot: np.ndarray, key: np.ndarray, eggs: np.ndarray) -> np.ndarray:
    """(..., 2) robot, (..., 3, 2) key members, (..., 3, n, 2) their eggs -> (..., 3, 2)
    ``[p_l, p_c, p_r]`` (see :func:`edge_points_from_members`)."""
    r = robot[..., None, None, :]
    ref = _bearing(key[..., 1, :], robot)  # bearing of the closest member
    rel = _wrap(_bearing(eggs, r) - ref[..., None, None])  # (..., 3, n)
    dist2 = np.sum((eggs[..., 1, :, :] - robot[..., None, :]) ** 2, axis=-1)  # (..., n)
    i_l = np.argmax(rel[..., 0, :], axis=-1)
    i_c = np.argmin(dist2, axis=-1)
    i_r = np.argmin(rel[..., 2, :], axis=-1)
    idx = np.stack([i_l, i_c, i_r], axis=-1)[..., None, None]  # (..., 3, 1, 1)
    return np.take_along_axis(eggs, idx, axis=-2)[..., 0, :]


def pentagons_from_keypoints(
    robot_xy: np.ndarray, edge_xy: np.ndarray, offset_m: float = 1.0
) -> np.ndarray:
    """Pentagons ``[p_l, p_c, p_r, p_ro, p_lo]`` from visible-edge points ``[p_l, p_c, p_r]``.

    Applies the midpoint rule (``p_c`` coinciding with ``p_l`` or ``p_r`` becomes their
    midpoint) and adds the two offset points ``offset_m`` behind ``p_l`` and ``p_r``, along the
    normal of ``p_l - p_r`` pointing away from the robot (away from the robot's side of the
    line ``p_l p_r``; if the robot is on that line, the side of ``p_c`` away from the robot; if
    ``p_l == p_r``, the direction from the robot to ``p_c``).

    Parameters
    ----------
    robot_xy : (..., 2) robot position, metres (broadcasts with the batch shape).
    edge_xy : (..., 3, 2) edge points ``[p_l, p_c, p_r]``, metres (e.g. predicted, with a
        leading step axis: (K, G, 3, 2)).
    offset_m : depth ``d`` of the pentagon behind the visible edge (1.0 m).

    Returns
    -------
    (..., 5, 2) pentagons, metres.
    """
    edge = np.asarray(edge_xy, dtype=float)
    if edge.shape[-2:] != (3, 2):
        raise ValueError(f"edge_xy must have shape (..., 3, 2), got {edge.shape}")
    robot = np.asarray(robot_xy, dtype=float)
    p_l, p_c, p_r = edge[..., 0, :], edge[..., 1, :], edge[..., 2, :]
    coincide = (np.hypot(*np.moveaxis(p_c - p_l, -1, 0)) <= _COINCIDE_M) | (
        np.hypot(*np.moveaxis(p_c - p_r, -1, 0)) <= _COINCIDE_M
    )
    p_c = np.where(coincide[..., None], 0.5 * (p_l + p_r), p_c)
    e = p_l - p_r
    e_len = np.hypot(e[..., 0], e[..., 1])
    normal = np.stack([-e[..., 1], e[..., 0]], axis=-1) / np.where(e_len > 0, e_len, 1.0)[..., None]
    side = np.sum(normal * (0.5 * (p_l + p_r) - robot), axis=-1)
    side = np.where(side == 0, np.sum(normal * (p_c - robot), axis=-1), side)
    normal = np.where((side < 0)[..., None], -normal, normal)
    to_c = p_c - robot
    to_c_len = np.hypot(to_c[..., 0], to_c[..., 1])
    fallback = to_c / np.where(to_c_len > 0, to_c_len, 1.0)[..., None]
    normal = np.where((e_len > 0)[..., None], normal, fallback)
    shift = offset_m * normal
    return np.stack([p_l, p_c, p_r, p_r + shift, p_l + shift], axis=-2)


def _pentagons_kernel(
    robot: np.ndarray, key: np.ndarray, offsets: np.ndarray, offset_m: float
) -> np.ndarray:  # pragma: no cover - compiled by numba; checked against the numpy path in tests
    """:func:`pentagons_from_members` for one robot position, as scalar loops.

    ``robot`` (2,); ``key`` (N, 3, 2) key members; ``offsets`` (N, 3, n, 2) their egg
    boundaries relative to them (:func:`~planners.geometry.egg.egg_offsets`). Returns
    (N, 5, 2): the same operations as :func:`edge_points_from_members` and
    :func:`pentagons_from_keypoints`, in the same order, without the per-call cost of some 60
    small array operations.
    """
    N, n = key.shape[0], offsets.shape[2]
    rx, ry = robot[0], robot[1]
    two_pi = 2.0 * np.pi
    out = np.empty((N, 5, 2))
    pts = np.empty((3, 2))
    for b in range(N):
        ref = math.atan2(key[b, 1, 1] - ry, key[b, 1, 0] - rx)
        for j in range(3):  # left: largest relative bearing; closest: nearest; right: smallest
            best = 0.0
            best_i = 0
            for i in range(n):
                ex = key[b, j, 0] + offsets[b, j, i, 0]
                ey = key[b, j, 1] + offsets[b, j, i, 1]
                if j == 1:
                    dx = ex - rx
                    dy = ey - ry
                    val = dx * dx + dy * dy
                    better = val < best
                else:
                    val = (math.atan2(ey - ry, ex - rx) - ref + np.pi) % two_pi - np.pi
                    better = val > best if j == 0 else val < best
                if i == 0 or better:
                    best = val
                    best_i = i
            pts[j, 0] = key[b, j, 0] + offsets[b, j, best_i, 0]
            pts[j, 1] = key[b, j, 1] + offsets[b, j, best_i, 1]
        lx, ly, cx, cy, qx, qy = pts[0, 0], pts[0, 1], pts[1, 0], pts[1, 1], pts[2, 0], pts[2, 1]
        if math.hypot(cx - lx, cy - ly) <= _COINCIDE_M or math.hypot(cx - qx, cy - qy) <= (
            _COINCIDE_M
        ):
            cx = 0.5 * (lx + qx)
            cy = 0.5 * (ly + qy)
        ex = lx - qx
        ey = ly - qy
        e_len = math.hypot(ex, ey)
        scale = e_len if e_len > 0 else 1.0
        nx = -ey / scale
        ny = ex / scale
        side = nx * (0.5 * (lx + qx) - rx) + ny * (0.5 * (ly + qy) - ry)
        if side == 0:
            side = nx * (cx - rx) + ny * (cy - ry)
        if side < 0:
            nx = -nx
            ny = -ny
        if not e_len > 0:
            tx = cx - rx
            ty = cy - ry
            t_len = math.hypot(tx, ty)
            t_scale = t_len if t_len > 0 else 1.0
            nx = tx / t_scale
            ny = ty / t_scale
        sx = offset_m * nx
        sy = offset_m * ny
        out[b, 0, 0], out[b, 0, 1] = lx, ly
        out[b, 1, 0], out[b, 1, 1] = cx, cy
        out[b, 2, 0], out[b, 2, 1] = qx, qy
        out[b, 3, 0], out[b, 3, 1] = qx + sx, qy + sy
        out[b, 4, 0], out[b, 4, 1] = lx + sx, ly + sy
    return out


_pentagons_compiled: Callable[..., np.ndarray] | None
try:  # compiled on first use (cached on disk); the numpy functions otherwise
    import numba

    _pentagons_compiled = numba.njit(cache=True, nogil=True)(_pentagons_kernel)
except ImportError:  # pragma: no cover - numba is a dependency; kept for bare installs
    _pentagons_compiled = None


def pentagons_from_members(
    robot_xy: np.ndarray,
    key_xy: np.ndarray,
    key_vel: np.ndarray,
    offset_m: float = 1.0,
    *,
    size_const: float = 0.35,
    egg_offset_m: float = 0.0,
    n_points: int = 20,
) -> np.ndarray:
    """Pentagons from the three key members (left, closest, right), batched.

    Parameters
    ----------
    robot_xy : (..., 2) robot position, metres (broadcasts with the batch shape).
    key_xy : (..., 3, 2) key member positions, order (left, closest, right), metres; e.g.
        (K, G, 3, 2) predicted positions.
    key_vel : (..., 3, 2) their velocities, m/s.
    offset_m : pentagon depth behind the visible edge (1.0 m).
    size_const, egg_offset_m, n_points : egg model parameters.

    Returns
    -------
    (..., 5, 2) pentagons ``[p_l, p_c, p_r, p_ro, p_lo]``, metres.

    With numba and one robot position (``robot_xy`` of shape (2,)) the compiled
    :func:`_pentagons_kernel` does the work (the same numbers).
    """
    robot = np.asarray(robot_xy, dtype=float)
    key = np.asarray(key_xy, dtype=float)
    if _pentagons_compiled is not None and robot.shape == (2,) and key.shape[-2:] == (3, 2):
        offsets = egg_offsets(key_vel, n_points, size_const, egg_offset_m)  # (..., 3, n, 2)
        batch = np.broadcast_shapes(key.shape[:-2], offsets.shape[:-3])
        flat_key = kernel_array(np.broadcast_to(key, (*batch, 3, 2))).reshape(-1, 3, 2)
        flat_off = kernel_array(
            np.broadcast_to(offsets, (*batch, *offsets.shape[-3:]))
        ).reshape(-1, 3, n_points, 2)
        pent = _pentagons_compiled(kernel_array(robot), flat_key, flat_off, float(offset_m))
        return pent.reshape(*batch, 5, 2)
    edge = edge_points_from_members(
        robot_xy,
        key_xy,
        key_vel,
        size_const=size_const,
        egg_offset_m=egg_offset_m,
        n_points=n_points,
    )
    return pentagons_from_keypoints(robot_xy, edge, offset_m)


def visible_edge_pentagon(
    robot_xy: np.ndarray,
    members_xy: np.ndarray,
    members_vel: np.ndarray,
    offset_m: float = 1.0,
    size_const: float = 0.35,
    *,
    egg_offset_m: float = 0.0,
    n_points: int = 20,
) -> np.ndarray:
    """Visible-edge pentagon of one group: :func:`visible_edge_pentagons` with every member
    in the one group.

    ``members_xy`` / ``members_vel``: (m, 2) member positions (m) and velocities (m/s),
    m >= 1; the other parameters as in :func:`visible_edge_pentagons`. Returns the (5, 2)
    pentagon ``[p_l, p_c, p_r, p_ro, p_lo]``, metres.
    """
    members = np.asarray(members_xy, dtype=float).reshape(-1, 2)
    vel = np.asarray(members_vel, dtype=float).reshape(-1, 2)
    if vel.shape != members.shape:
        raise ValueError(f"members_vel {vel.shape} must match members_xy {members.shape}")
    if members.shape[0] == 0:
        raise ValueError("a group needs at least one member")
    one_group = np.zeros(members.shape[0], dtype=np.int64)
    pent, _ = visible_edge_pentagons(robot_xy, members, vel, one_group, offset_m=offset_m,
                                     size_const=size_const, egg_offset_m=egg_offset_m,
                                     n_points=n_points)
    return pent[0]


def visible_edge_pentagons(
    robot_xy: np.ndarray,
    pos_m: np.ndarray,
    vel_mps: np.ndarray,
    labels: np.ndarray,
    *,
    offset_m: float = 1.0,
    size_const: float = 0.35,
    egg_offset_m: float = 0.0,
    n_points: int = 20,
) -> tuple[np.ndarray, np.ndarray]:
    """Pentagons of all groups at once.

    Parameters
    ----------
    robot_xy : (2,) robot position, metres.
    pos_m, vel_mps : (n, 2) entity positions (m) and velocities (m/s).
    labels : (n,) group labels 0..G-1.
    offset_m : pentagon depth behind the visible edge (1.0 m).
    size_const : egg size constant (0.35; UNIV 0.25).
    egg_offset_m : subtracted from the egg radius (0.5 m for LiDAR points, else 0).
    n_points : egg boundary points (20).

    Returns
    -------
    pentagons : (G, 5, 2) metres.
    keys : (G, 3) int64 key member indices (left, closest, right) into ``pos_m``.
    """
    pos = np.asarray(pos_m, dtype=float).reshape(-1, 2)
    vel = np.asarray(vel_mps, dtype=float).reshape(-1, 2)
    keys = group_keypoints(robot_xy, pos, labels)
    if keys.shape[0] == 0:
        return np.zeros((0, 5, 2)), keys
    pent = pentagons_from_members(
        robot_xy,
        pos[keys],
        vel[keys],
        offset_m,
        size_const=size_const,
        egg_offset_m=egg_offset_m,
        n_points=n_points,
    )
    return pent, keys


def convex_hull_group_space(
    members_xy: np.ndarray,
    members_vel: np.ndarray,
    size_const: float = 0.35,
    offset_m: float = 0.0,
    n_points: int = 20,
) -> np.ndarray:
    """G-MPC group space: the convex hull of the members' egg boundaries.

    Parameters
    ----------
    members_xy : (m, 2) member positions, metres, m >= 1.
    members_vel : (m, 2) member velocities, m/s.
    size_const : egg size constant (0.35; UNIV 0.25).
    offset_m : subtracted from the egg radius (0.5 m for LiDAR points, else 0).
    n_points : egg boundary points per member (20).

    Returns
    -------
    (h, 2) counter-clockwise hull vertices, metres.
    """
    members = np.asarray(members_xy, dtype=float).reshape(-1, 2)
    if members.shape[0] == 0:
        raise ValueError("a group needs at least one member")
    eggs = egg_boundary(
        members, np.asarray(members_vel, dtype=float).reshape(-1, 2), n_points, size_const, offset_m
    )
    return convex_hull_space(eggs.reshape(-1, 2))


def convex_hull_group_spaces(
    pos_m: np.ndarray,
    vel_mps: np.ndarray,
    labels: np.ndarray,
    *,
    size_const: float = 0.35,
    offset_m: float = 0.0,
    n_points: int = 20,
    n_vertices: int | None = None,
) -> np.ndarray:
    """Convex-hull spaces of all groups, padded to one array.

    Parameters
    ----------
    pos_m, vel_mps : (n, 2) positions (m) and velocities (m/s).
    labels : (n,) group labels 0..G-1.
    size_const, offset_m, n_points : as in :func:`convex_hull_group_space`.
    n_vertices : padded length V (default: the longest hull).

    Returns
    -------
    (G, V, 2) hulls padded by repeating their last vertex, metres.
    """
    pos = np.asarray(pos_m, dtype=float).reshape(-1, 2)
    vel = np.asarray(vel_mps, dtype=float).reshape(-1, 2)
    lab = np.asarray(labels, dtype=np.int64).reshape(-1)
    eggs = egg_boundary(pos, vel, n_points, size_const, offset_m)  # (n, n_points, 2)
    n_groups = int(lab.max()) + 1 if lab.size else 0
    hulls = [convex_hull_space(eggs[lab == g].reshape(-1, 2)) for g in range(n_groups)]
    return pad_polygons(hulls, n_vertices)
