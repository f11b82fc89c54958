"""Grouping of entities (pedestrians or scan points) by nested DBSCAN passes.

Three passes of DBSCAN with ``min_samples=1``, each inside the clusters of the previous pass
(REFERENCE.md §1.2, as in G-MPC):

1. direction: the unit velocity vector, clustered by Euclidean distance with
   ``eps = radians(angle_deg)`` (30 deg -> 0.5236). Read literally, "30 deg used as a
   Euclidean distance between unit vectors" is the angle in radians applied to the chord, so
   two headings join when ``2 sin(dtheta / 2) <= 0.5236``, i.e. ``dtheta <= 30.36 deg``;
2. speed ``|v|`` with ``eps = speed_mps`` (1.0 m/s);
3. position with ``eps = pos_m`` (2.0 m).

Entities slower than ``slow_mps`` (0.5 m/s) get zero direction and zero speed, so they
group only with one another (a zero vector is 1.0 from every unit vector) and then by
position.

With ``min_samples=1`` every point is a core point, so a DBSCAN pass is exactly the
connected components of the graph joining points at distance ``<= eps`` (scikit-learn's
rule), and a pass inside labels ``L`` is the components of that graph restricted to pairs
with equal ``L``. Direction and speed components are found by sorting (a 1-D or circular
eps-graph's components are the runs between gaps larger than eps); positions use a k-d tree
(every pair within eps for small sets; from 128 points, as for scans, a grid of eps / sqrt(2)
cells that needs only O(n) edges, see :func:`_components_grid`).
Below 128 entities (a planner step with perfect perception: about ten people) the three passes
run in one compiled kernel over all pairs (:func:`_nested_dense_kernel`), which gives the same
labels without the per-call costs of sorting, k-d trees and sparse graphs.
The tests check the result against scikit-learn's DBSCAN run pass by pass.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from planners.errors import ConfigError
from planners.geometry.arrays import kernel_array

_UNIV = "univ"


@dataclass(frozen=True)
class GroupingParams:
    """Thresholds of the three nested DBSCAN passes (G-MPC's defaults).

    Attributes
    ----------
    angle_deg : direction threshold; ``radians(angle_deg)`` is the eps between unit vectors.
    speed_mps : speed eps, m/s.
    pos_m : position eps, m.
    slow_mps : entities slower than this get zero direction and speed.
    """

    angle_deg: float = 30.0
    speed_mps: float = 1.0
    pos_m: float = 2.0
    slow_mps: float = 0.5

    def __post_init__(self) -> None:
        for name in ("angle_deg", "speed_mps", "pos_m"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0:
                raise ConfigError(f"GroupingParams.{name} must be positive, got {value}")
        if not np.isfinite(self.slow_mps) or self.slow_mps < 0:
            raise ConfigError(f"GroupingParams.slow_mps must be >= 0, got {self.slow_mps}")

    @property
    def direction_eps(self) -> float:
        """Eps of the direction pass, a Euclidean distance between unit vectors."""
        return float(np.deg2rad(self.angle_deg))

    @classmethod
    def for_scene(cls, scene: str, *, lidar: bool = False) -> GroupingParams:
        """The paper's parameters for ``scene``.

        UNIV uses 15 deg, 0.5 m/s and 1.5 m; every other scene 30 deg, 1.0 m/s, 2.0 m. For
        LiDAR points the position eps is 0.5 m smaller (1.5 m; UNIV 1.0 m).
        """
        univ = scene.lower() == _UNIV
        angle_deg, speed_mps, pos_m = (15.0, 0.5, 1.5) if univ else (30.0, 1.0, 2.0)
        if lidar:
            pos_m -= 0.5
        return cls(angle_deg=angle_deg, speed_mps=speed_mps, pos_m=pos_m)


def direction_speed_features(
    vel_mps: np.ndarray, slow_mps: float = 0.5
) -> tuple[np.ndarray, np.ndarray]:
    """Features of the direction and speed passes.

    Parameters
    ----------
    vel_mps : (n, 2) velocities, m/s.
    slow_mps : entities with ``|v| < slow_mps`` get zero direction and speed.

    Returns
    -------
    direction : (n, 2) unit velocity vectors (zero for slow entities).
    speed : (n,) speeds in m/s (zero for slow entities).
    """
    vel = np.asarray(vel_mps, dtype=float).reshape(-1, 2)
    speed = np.hypot(vel[:, 0], vel[:, 1])
    moving = speed >= slow_mps
    moving &= speed > 0
    safe = np.where(moving, speed, 1.0)
    direction = np.where(moving[:, None], vel / safe[:, None], 0.0)
    return direction, np.where(moving, speed, 0.0)


def _relabel(keys: np.ndarray) -> np.ndarray:
    """Dense labels 0..G-1 numbered in order of each cluster's first member."""
    _, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
    rank = np.empty(first.shape[0], dtype=np.int64)
    rank[np.argsort(first, kind="stable")] = np.arange(first.shape[0])
    return rank[inverse.reshape(-1)]


def _components_1d(values: np.ndarray, eps: float, within: np.ndarray) -> np.ndarray:
    """Components of the 1-D eps-graph restricted to equal ``within`` labels, (n,) keys."""
    order = np.lexsort((values, within))
    v, w = values[order], within[order]
    new = np.ones(order.shape[0], dtype=bool)
    new[1:] = (w[1:] != w[:-1]) | (np.abs(v[1:] - v[:-1]) > eps)
    keys = np.empty(order.shape[0], dtype=np.int64)
    keys[order] = np.cumsum(new) - 1
    return keys


def _components_direction(direction: np.ndarray, eps: float) -> np.ndarray:
    """Components of the eps-graph of unit (or zero) vectors, (n,) keys.

    Moving entities lie on the unit circle: sorted by angle, a component is a run whose
    consecutive chords are ``<= eps``, and the runs at both ends merge when the wrap-around
    chord is too. Zero vectors are one more component (each is 1.0 from every unit vector;
    for eps >= 1 the general k-d tree search is used instead).
    """
    n = direction.shape[0]
    if eps >= 1.0:
        return _components_radius(direction, eps, np.zeros(n, dtype=np.int64))
    keys = np.full(n, -1, dtype=np.int64)
    moving = np.flatnonzero(np.any(direction != 0.0, axis=1))
    still = np.setdiff1d(np.arange(n), moving)
    if moving.size:
        d = direction[moving]
        order = np.argsort(np.arctan2(d[:, 1], d[:, 0]), kind="stable")
        ds = d[order]
        nxt = np.roll(ds, -1, axis=0)
        chord = np.hypot(nxt[:, 0] - ds[:, 0], nxt[:, 1] - ds[:, 1])  # chord[i]: i -> i+1
        new = np.zeros(order.shape[0], dtype=bool)
        new[1:] = chord[:-1] > eps
        run = np.cumsum(new)
        if run[-1] > 0 and chord[-1] <= eps:  # wrap-around joins the last run to the first
            run[run == run[-1]] = 0
        keys[moving[order]] = run
    if still.size:
        keys[still] = (keys.max() + 1) if moving.size else 0
    return keys


_GRID_MIN_POINTS = 128
"""From this many points on, eps-graph components use the grid search below."""

# Cell offsets (dx, dy), |dx|, |dy| <= 2, one of each +-pair: cells of side eps / sqrt(2)
# further apart than that hold no pair within eps, and one side of a pair finds the edge.
_HALF_OFFSETS = np.array(
    [(dx, dy) for dx in range(-2, 3) for dy in range(-2, 3) if dx > 0 or (dx == 0 and dy > 0)]
)


def _components_pairs(points: np.ndarray, eps: float, within: np.ndarray) -> np.ndarray:
    """Eps-graph components from every pair within eps (k-d tree); (n,) keys."""
    n = points.shape[0]
    pairs = cKDTree(points).query_pairs(eps, output_type="ndarray")
    if pairs.size:
        pairs = pairs[within[pairs[:, 0]] == within[pairs[:, 1]]]
    return _components_edges(n, pairs[:, 0], pairs[:, 1])


def _components_edges(n: int, src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    graph = coo_matrix((np.ones(src.shape[0]), (src, dst)), shape=(n, n))
    _, keys = connected_components(graph, directed=False)
    return keys.astype(np.int64)


def _cell_keys(
    points: np.ndarray, eps: float, within: np.ndarray
) -> tuple[np.ndarray, int] | None:
    """Grid cell of every point, ``(keys (n,) int64, span_y)``; None if keys would overflow.

    Square cells of side just under ``eps / sqrt(2)`` (all points of a cell are within eps of
    each other); the ``within`` label is part of the key, so cells of different labels differ.
    A neighbour ``(dx, dy)`` cells away has key ``key + dx * span_y + dy``.
    """
    side = eps / np.sqrt(2.0) * (1.0 - 1e-9)
    scaled = np.floor(points / side)
    scaled -= scaled.min(axis=0) - 2.0  # cells >= 2, so neighbours never go negative
    span = scaled.max(axis=0) + 3.0
    w = (within - within.min()).astype(float)
    if (w.max() + 1.0) * span[0] * span[1] >= 2.0**62:
        return None
    cell = scaled.astype(np.int64)
    span_y = int(span[1])
    key = (w.astype(np.int64) * int(span[0]) + cell[:, 0]) * span_y + cell[:, 1]
    return key, span_y


def _components_grid(points: np.ndarray, eps: float, within: np.ndarray) -> np.ndarray | None:
    """Eps-graph components with O(n) edges, for dense point sets such as scans; (n,) keys.

    Points are binned into square cells of side just under ``eps / sqrt(2)``, so all points of
    a cell are within eps of each other and are chained to the cell's first point. Two cells at
    most two apart are joined when some pair across them is within eps: for every point and
    every occupied neighbour cell, the nearest point of that cell is found with one k-d tree
    over ``(x, y, lift * cell)`` (a different cell is then at least ``lift > eps`` away). The
    ``within`` label is part of the cell, so cells of different labels never join. Returns None
    when the cell keys would overflow int64 (then use :func:`_components_pairs`).
    """
    n = points.shape[0]
    cells = _cell_keys(points, eps, within)
    if cells is None:
        return None
    key, span_y = cells
    ukeys, first, cid = np.unique(key, return_index=True, return_inverse=True)
    cid = cid.reshape(-1)
    target_key = key[:, None] + (_HALF_OFFSETS[:, 0] * span_y + _HALF_OFFSETS[:, 1])
    at = np.minimum(np.searchsorted(ukeys, target_key), ukeys.shape[0] - 1)
    qi, qo = np.nonzero(ukeys[at] == target_key)
    if qi.size:  # keep the points within eps of the target cell's bounding box
        order = np.argsort(cid, kind="stable")
        starts = np.flatnonzero(np.r_[True, np.diff(cid[order]) != 0])
        lo = np.minimum.reduceat(points[order], starts, axis=0)
        hi = np.maximum.reduceat(points[order], starts, axis=0)
        tc = at[qi, qo]
        p = points[qi]
        out = np.maximum(np.maximum(lo[tc] - p, p - hi[tc]), 0.0)
        near = np.hypot(out[:, 0], out[:, 1]) <= eps
        qi, qo = qi[near], qo[near]
    src, dst = [np.arange(n), qi[:0]], [first[cid], qi[:0]]
    if qi.size:
        lift = 4.0 * eps
        tree = cKDTree(np.column_stack([points, lift * cid]))
        query = np.column_stack([points[qi], lift * at[qi, qo]])
        _, j = tree.query(query, k=1, distance_upper_bound=eps * (1.0 + 1e-6))
        found = j < n
        qi, j = qi[found], j[found]
        gap = points[qi] - points[j]
        close = np.hypot(gap[:, 0], gap[:, 1]) <= eps
        src.append(qi[close])
        dst.append(j[close])
    return _components_edges(n, np.concatenate(src), np.concatenate(dst))


def _cell_union_kernel(
    pts: np.ndarray,
    ukeys: np.ndarray,
    starts: np.ndarray,
    offsets: np.ndarray,
    eps2: float,
) -> np.ndarray:  # pragma: no cover - compiled by numba; checked against scikit-learn in tests
    """Union-find over occupied grid cells; (C,) root cell of every cell.

    ``pts`` (n, 2) are sorted by cell; cell ``c`` holds ``pts[starts[c]:starts[c + 1]]`` and
    has key ``ukeys[c]`` (sorted). Every point of a cell is within eps of every other, so a
    cell is one node; two cells join when a pair across them is within eps (squared
    ``eps2``). ``offsets`` are the key differences of the neighbour cells (one of each +-pair).
    """
    n_cells = ukeys.shape[0]
    parent = np.arange(n_cells)
    for c in range(n_cells):
        for o in range(offsets.shape[0]):
            target = ukeys[c] + offsets[o]
            d = np.searchsorted(ukeys, target)
            if d >= n_cells or ukeys[d] != target:
                continue
            ra = c
            while parent[ra] != ra:
                ra = parent[ra]
            rb = d
            while parent[rb] != rb:
                rb = parent[rb]
            if ra == rb:
                continue
            joined = False
            for i in range(starts[c], starts[c + 1]):
                for j in range(starts[d], starts[d + 1]):
                    dx = pts[i, 0] - pts[j, 0]
                    dy = pts[i, 1] - pts[j, 1]
                    if dx * dx + dy * dy <= eps2:
                        joined = True
                        break
                if joined:
                    break
            if joined:
                if ra < rb:
                    parent[rb] = ra
                else:
                    parent[ra] = rb
    for c in range(n_cells):
        r = c
        while parent[r] != r:
            r = parent[r]
        parent[c] = r
    return parent


_cell_union: Callable[..., np.ndarray] | None
try:  # numba compiles the kernel on first use (cached on disk); the k-d tree grid otherwise
    import numba

    _cell_union = numba.njit(cache=True, nogil=True)(_cell_union_kernel)
except ImportError:  # pragma: no cover - numba is a dependency; kept for bare installs
    _cell_union = None


def _components_cells(points: np.ndarray, eps: float, within: np.ndarray) -> np.ndarray | None:
    """Eps-graph components by union-find over grid cells (numba); (n,) keys.

    Same cells as :func:`_components_grid` (side just under ``eps / sqrt(2)``, the ``within``
    label part of the key); the kernel joins neighbour cells at the first pair within eps and
    skips cell pairs already joined. Returns None without numba or when keys would overflow.
    """
    union = _cell_union
    cells = None if union is None else _cell_keys(points, eps, within)
    if union is None or cells is None:
        return None
    key, span_y = cells
    order = np.argsort(key, kind="stable")
    ukeys, starts, cid = np.unique(key[order], return_index=True, return_inverse=True)
    starts = np.append(starts, order.shape[0]).astype(np.int64)
    offsets = (_HALF_OFFSETS[:, 0] * span_y + _HALF_OFFSETS[:, 1]).astype(np.int64)
    root = union(np.ascontiguousarray(points[order]), ukeys, starts, offsets, eps * eps)
    keys = np.empty(points.shape[0], dtype=np.int64)
    keys[order] = root[cid.reshape(-1)]
    return keys


def _components_radius(points: np.ndarray, eps: float, within: np.ndarray) -> np.ndarray:
    """Components of the Euclidean eps-graph (``<= eps``) restricted to equal ``within``."""
    if points.shape[0] >= _GRID_MIN_POINTS:
        keys = _components_cells(points, eps, within)
        if keys is not None:
            return keys
        keys = _components_grid(points, eps, within)
        if keys is not None:
            return keys
    return _components_pairs(points, eps, within)


def _dense_union_kernel(
    feat: np.ndarray, eps: float, within: np.ndarray, parent: np.ndarray
) -> None:  # pragma: no cover - compiled by numba; checked against scikit-learn in tests
    """Eps-graph components over all pairs, restricted to equal ``within``, into ``parent``.

    ``feat`` (n, d) features; two points join when their Euclidean distance is ``<= eps``.
    ``parent`` (n,) is overwritten with the lowest member index of each point's component.
    """
    n, d = feat.shape[0], feat.shape[1]
    for i in range(n):
        parent[i] = i
    for i in range(n):
        for j in range(i + 1, n):
            if within[i] != within[j]:
                continue
            d2 = 0.0
            for c in range(d):
                diff = feat[i, c] - feat[j, c]
                d2 += diff * diff
            if math.sqrt(d2) > eps:
                continue
            ri = i
            while parent[ri] != ri:
                ri = parent[ri]
            rj = j
            while parent[rj] != rj:
                rj = parent[rj]
            if ri < rj:
                parent[rj] = ri
            elif rj < ri:
                parent[ri] = rj
    for i in range(n):
        r = i
        while parent[r] != r:
            r = parent[r]
        parent[i] = r


def _nested_dense_kernel(
    pos: np.ndarray, vel: np.ndarray, eps: np.ndarray
) -> np.ndarray:  # pragma: no cover - compiled by numba; checked against scikit-learn in tests
    """The three nested passes of :func:`group_labels` over all pairs; (n,) int64 labels.

    ``pos``, ``vel`` (n, 2); ``eps`` (4,): direction eps, speed eps (m/s), position eps (m),
    ``slow_mps``. Features as :func:`direction_speed_features`; labels 0..G-1 numbered in
    order of each group's first member (as :func:`_relabel`).
    """
    slow_mps = eps[3]
    n = pos.shape[0]
    direction = np.zeros((n, 2))
    speed = np.zeros((n, 1))
    for i in range(n):
        s = math.hypot(vel[i, 0], vel[i, 1])
        if s >= slow_mps and s > 0:
            direction[i, 0] = vel[i, 0] / s
            direction[i, 1] = vel[i, 1] / s
            speed[i, 0] = s
    keys = np.zeros(n, dtype=np.int64)
    parent = np.empty(n, dtype=np.int64)
    _dense_union(direction, eps[0], keys, parent)
    keys[:] = parent
    _dense_union(speed, eps[1], keys, parent)
    keys[:] = parent
    _dense_union(pos, eps[2], keys, parent)
    labels = np.full(n, -1, dtype=np.int64)
    nxt = 0
    for i in range(n):  # roots are the lowest member index, so they come first
        r = parent[i]
        if labels[r] < 0:
            labels[r] = nxt
            nxt += 1
        labels[i] = labels[r]
    return labels


_DENSE_MAX_POINTS = 128
"""Below this many entities, :func:`group_labels` runs :func:`_nested_dense_kernel`."""

_nested_dense: Callable[..., np.ndarray] | None
try:  # compiled on first use (cached on disk), as the cell kernel above
    import numba

    _dense_union = numba.njit(cache=True, nogil=True)(_dense_union_kernel)
    _nested_dense = numba.njit(cache=True, nogil=True)(_nested_dense_kernel)
except ImportError:  # pragma: no cover - numba is a dependency; kept for bare installs
    _nested_dense = None


def cluster_points(points_m: np.ndarray, eps_m: float) -> np.ndarray:
    """DBSCAN with ``min_samples=1`` of a point set: connected components at ``<= eps_m``.

    Parameters
    ----------
    points_m : (n, 2) points, metres.
    eps_m : neighbourhood radius, metres.

    Returns
    -------
    (n,) int labels 0..C-1, numbered in order of each cluster's first point.
    """
    pts = np.asarray(points_m, dtype=float).reshape(-1, 2)
    if pts.shape[0] == 0:
        return np.zeros(0, dtype=np.int64)
    return _relabel(_components_radius(pts, eps_m, np.zeros(pts.shape[0], dtype=np.int64)))


def group_labels(
    pos_m: np.ndarray, vel_mps: np.ndarray, params: GroupingParams | None = None
) -> np.ndarray:
    """Group memberships by three nested DBSCAN passes (direction, speed, position).

    Parameters
    ----------
    pos_m : (n, 2) positions, metres.
    vel_mps : (n, 2) velocities, m/s.
    params : thresholds; default :class:`GroupingParams` ().

    Returns
    -------
    (n,) int64 labels 0..G-1, numbered in order of each group's first member.
    """
    p = GroupingParams() if params is None else params
    pos = np.asarray(pos_m, dtype=float).reshape(-1, 2)
    vel = np.asarray(vel_mps, dtype=float).reshape(-1, 2)
    if pos.shape != vel.shape:
        raise ValueError(f"pos_m {pos.shape} and vel_mps {vel.shape} must have the same shape")
    if pos.shape[0] == 0:
        return np.zeros(0, dtype=np.int64)
    if _nested_dense is not None and pos.shape[0] < _DENSE_MAX_POINTS:
        eps = np.array([p.direction_eps, p.speed_mps, p.pos_m, p.slow_mps])
        return _nested_dense(kernel_array(pos), kernel_array(vel), eps)
    return _nested_sorted(pos, vel, p)


def _nested_sorted(pos: np.ndarray, vel: np.ndarray, p: GroupingParams) -> np.ndarray:
    """:func:`group_labels` by sorting and k-d trees (any size; no numba needed)."""
    direction, speed = direction_speed_features(vel, p.slow_mps)
    by_direction = _components_direction(direction, p.direction_eps)
    by_speed = _components_1d(speed, p.speed_mps, by_direction)
    return _relabel(_components_radius(pos, p.pos_m, by_speed))


def groups_from_labels(labels: np.ndarray) -> list[np.ndarray]:
    """Member indices of each group.

    Parameters
    ----------
    labels : (n,) int labels 0..G-1.

    Returns
    -------
    G int64 arrays of member indices (ascending); group ``g`` is element ``g``.
    """
    lab = np.asarray(labels, dtype=np.int64).reshape(-1)
    if lab.size == 0:
        return []
    if lab.min() < 0:
        raise ValueError("labels must be non-negative")
    order = np.argsort(lab, kind="stable")
    counts = np.bincount(lab)
    return [a.astype(np.int64) for a in np.split(order, np.cumsum(counts)[:-1])]
