"""Perception stage: an observation -> entities (positions and velocities) to be grouped.

:class:`PedestrianPerception` is perfect perception: the entities are the pedestrians.
:class:`ScanPerception` turns a 2D LiDAR scan into entities, one per scan point
(REFERENCE.md §1.1): the scan is clustered by DBSCAN (``min_samples=1``, eps 0.5 m), clusters
larger than a size limit (static obstacles such as walls) are dropped, and each point gets a
velocity, either the simulator's per-point velocity (``velocity_mode="true"``) or by tracking
(``"tracking"``): each cluster centroid is matched to the nearest centroid of the previous scan
within a gate, and the finite difference over the time step is the velocity of all its points.

:class:`ScanPeoplePerception` turns the scan into people instead, one entity per body
(edge-MPC's LiDAR default, docs/fidelity.md "One egg per person"): the scan points are
clustered by DBSCAN with a small radius (0.15 m, so two people side by side with a 0.3 m gap
between their shoulders stay two), a cluster wider than a body is split into as many bodies as
fit across it (:func:`split_wide_clusters`: the simulated people are circles that overlap when
two walk close), clusters of fewer than 3 points (a ray grazing a body's edge) are dropped, and
each body's centre is the circle of the known radius fitted behind its visible arc
(:func:`fit_circle_centres`). Its velocity is the mean of its points' velocities (the
simulator's scan flow, ``velocity_mode="true"``) or the finite difference of its centre
matched to the previous scan's (``"tracking"``, :func:`match_velocities`).

Its speed (scan -> entities -> groups -> pentagons) is measured by ``crowdnav speed``
(:mod:`analysis.benchmarks.perception`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.spatial import cKDTree

from planners.errors import ConfigError
from planners.grouping import cluster_points
from planners.types import Observation

VelocityMode = Literal["true", "tracking"]
VELOCITY_MODES: tuple[str, ...] = ("true", "tracking")
SplitRule = Literal["chord", "bearing"]
SPLIT_RULES: tuple[str, ...] = ("chord", "bearing")


def _check_velocity_mode(velocity_mode: str) -> None:
    if velocity_mode not in VELOCITY_MODES:
        raise ConfigError(
            f"velocity_mode must be one of {', '.join(VELOCITY_MODES)}, got {velocity_mode!r}"
        )


def _wrap(angle_rad: np.ndarray) -> np.ndarray:
    """Angles wrapped to [-pi, pi)."""
    return (angle_rad + np.pi) % (2.0 * np.pi) - np.pi


def scan_points(obs: Observation) -> np.ndarray:
    """(M, 2) world points of ``obs.scan_m`` (metres; none without a scan)."""
    if obs.scan_m is None:
        return np.zeros((0, 2))
    return np.asarray(obs.scan_m, dtype=float).reshape(-1, 2)


def scan_velocities(obs: Observation, pts: np.ndarray, owner: str) -> np.ndarray:
    """(M, 2) per-point velocities ``obs.scan_vel_mps`` (m/s) matching ``pts`` (M, 2), for a
    perception in ``velocity_mode='true'`` (``owner`` names it in the error).

    Raises ValueError without them or when their shape is not the points'."""
    if obs.scan_vel_mps is None:
        raise ValueError(
            f"{owner}(velocity_mode='true') needs Observation.scan_vel_mps; "
            "use velocity_mode='tracking' for scans without per-point velocities"
        )
    vel = np.asarray(obs.scan_vel_mps, dtype=float).reshape(-1, 2)
    if vel.shape != pts.shape:
        raise ValueError(f"scan_vel_mps {vel.shape} does not match scan_m {pts.shape}")
    return vel


def cluster_means(values: np.ndarray, labels: np.ndarray, n_clusters: int) -> np.ndarray:
    """(M, 2) values, (M,) labels 0..C-1 -> (C, 2) per-cluster means (every label used)."""
    counts = np.bincount(labels, minlength=n_clusters)
    out = np.zeros((n_clusters, 2))
    if n_clusters:
        out[:, 0] = np.bincount(labels, values[:, 0], n_clusters) / counts
        out[:, 1] = np.bincount(labels, values[:, 1], n_clusters) / counts
    return out


def cluster_diagonals(pts_m: np.ndarray, labels: np.ndarray, n_clusters: int) -> np.ndarray:
    """(M, 2) points (m), (M,) labels 0..C-1 -> (C,) bounding-box diagonal of each cluster (m)."""
    lo = np.full((n_clusters, 2), np.inf)
    hi = np.full((n_clusters, 2), -np.inf)
    np.minimum.at(lo, labels, pts_m)
    np.maximum.at(hi, labels, pts_m)
    return np.hypot(*(hi - lo).T) if n_clusters else np.zeros(0)


def match_velocities(
    prev_m: np.ndarray | None, now_m: np.ndarray, step_s: float, gate_m: float
) -> np.ndarray:
    """Velocities (m/s) of the (C, 2) positions ``now_m`` from the nearest of the (P, 2)
    positions ``prev_m`` of ``step_s`` seconds before, within ``gate_m`` metres; (C, 2), zero
    where none is that close (a new track) or there is no previous scan."""
    vel = np.zeros_like(now_m)
    if prev_m is None or prev_m.shape[0] == 0 or now_m.shape[0] == 0:
        return vel
    dist, idx = cKDTree(prev_m).query(now_m, distance_upper_bound=gate_m)
    hit = np.isfinite(dist)
    vel[hit] = (now_m[hit] - prev_m[idx[hit]]) / step_s
    return vel


def split_wide_clusters(
    pts_m: np.ndarray, labels: np.ndarray, robot_xy: np.ndarray, body_width_m: float
) -> np.ndarray:
    """Split every cluster that is wider than one body into as many bodies as fit across it.

    Two people closer than the clustering radius (or, in the simulator, whose circles overlap)
    give one contiguous arc. A cluster's width is the chord between its two extreme points by
    bearing from the robot (one circle of radius r seen from outside: at most 2r); it is cut into
    ``k = max(1, round(width / body_width_m))`` sectors of equal bearing span.

    Parameters
    ----------
    pts_m : (M, 2) scan points, metres.
    labels : (M,) cluster labels 0..C-1, every label used.
    robot_xy : (2,) the scanner's position, metres.
    body_width_m : the width of one body across the line of sight (2 x its radius), metres.

    Returns
    -------
    (M,) labels 0..P-1 (P >= C), numbered by cluster, then by bearing within it.
    """
    if labels.size == 0:
        return labels.astype(np.int64)
    n = int(labels.max()) + 1
    d = pts_m - np.asarray(robot_xy, float).reshape(2)
    bearing = np.arctan2(d[:, 1], d[:, 0])
    ref_vec = cluster_means(np.stack([np.cos(bearing), np.sin(bearing)], axis=1), labels, n)
    rel = _wrap(bearing - np.arctan2(ref_vec[:, 1], ref_vec[:, 0])[labels])  # (M,)
    order = np.lexsort((rel, labels))
    sorted_lab = labels[order]
    first = order[np.searchsorted(sorted_lab, np.arange(n), side="left")]
    last = order[np.searchsorted(sorted_lab, np.arange(n), side="right") - 1]
    width = np.hypot(*(pts_m[last] - pts_m[first]).T)  # (C,)
    k = np.maximum(1, np.floor(width / body_width_m + 0.5)).astype(np.int64)
    span = rel[last] - rel[first]
    frac = (rel - rel[first][labels]) / np.where(span > 0, span, 1.0)[labels]
    sub = np.clip(np.floor(frac * k[labels]).astype(np.int64), 0, k[labels] - 1)
    start = np.cumsum(k) - k
    _, out = np.unique(start[labels] + sub, return_inverse=True)
    return out.reshape(-1).astype(np.int64)


def split_by_bearing_span(
    pts_m: np.ndarray, labels: np.ndarray, robot_xy: np.ndarray, radius_m: float
) -> np.ndarray:
    """:func:`split_wide_clusters` by the bearing span instead of the chord.

    A circle of radius r whose near side is at range rho spans ``2 asin(r / (rho + r))`` of
    bearing; a cluster spanning ``s`` at its median range is cut into ``k = max(1, round(s /
    that))`` sectors of equal bearing span. Unlike the chord, this counts the bodies of a cluster
    that wraps around the robot (people on several sides of it, close by).

    Parameters
    ----------
    pts_m : (M, 2) scan points, metres.
    labels : (M,) cluster labels 0..C-1, every label used.
    robot_xy : (2,) the scanner's position, metres.
    radius_m : the bodies' radius, metres.

    Returns
    -------
    (M,) labels 0..P-1 (P >= C), numbered by cluster, then by bearing within it.
    """
    if labels.size == 0:
        return labels.astype(np.int64)
    n = int(labels.max()) + 1
    d = pts_m - np.asarray(robot_xy, float).reshape(2)
    bearing = np.arctan2(d[:, 1], d[:, 0])
    rng_m = np.hypot(d[:, 0], d[:, 1])
    ref_vec = cluster_means(np.stack([np.cos(bearing), np.sin(bearing)], axis=1), labels, n)
    rel = _wrap(bearing - np.arctan2(ref_vec[:, 1], ref_vec[:, 0])[labels])  # (M,)
    lo = np.full(n, np.inf)
    hi = np.full(n, -np.inf)
    np.minimum.at(lo, labels, rel)
    np.maximum.at(hi, labels, rel)
    order = np.lexsort((rng_m, labels))
    counts = np.bincount(labels, minlength=n)
    median = rng_m[order[np.cumsum(counts) - counts + counts // 2]]  # (C,)
    body = 2.0 * np.arcsin(radius_m / (median + radius_m))
    span = hi - lo
    k = np.maximum(1, np.floor(span / body + 0.5)).astype(np.int64)
    frac = (rel - lo[labels]) / np.where(span > 0, span, 1.0)[labels]
    sub = np.clip(np.floor(frac * k[labels]).astype(np.int64), 0, k[labels] - 1)
    start = np.cumsum(k) - k
    _, out = np.unique(start[labels] + sub, return_inverse=True)
    return out.reshape(-1).astype(np.int64)


def fit_circle_centres(
    pts_m: np.ndarray,
    labels: np.ndarray,
    robot_xy: np.ndarray,
    radius_m: float,
    n_iter: int = 10,
) -> np.ndarray:
    """Centre of the circle of known radius behind each cluster's visible arc.

    Least squares ``min_c sum_i (|p_i - c| - r)^2`` per cluster by the fixed-point iteration
    ``c <- mean_i (p_i + r (c - p_i) / |c - p_i|)``, started at the cluster's centroid moved
    ``r`` further from the robot along its line of sight (the centre lies behind the arc).

    Parameters
    ----------
    pts_m : (M, 2) scan points, metres.
    labels : (M,) labels 0..P-1, every label used.
    robot_xy : (2,) the scanner's position, metres.
    radius_m : the bodies' radius, metres (the simulator's circles: 0.5 m).
    n_iter : fixed-point iterations.

    Returns
    -------
    (P, 2) centres, metres.
    """
    n = int(labels.max()) + 1 if labels.size else 0
    if n == 0:
        return np.zeros((0, 2))
    centroid = cluster_means(pts_m, labels, n)
    ray = centroid - np.asarray(robot_xy, float).reshape(2)
    c = centroid + radius_m * ray / np.maximum(np.hypot(*ray.T), 1e-9)[:, None]
    for _ in range(n_iter):
        d = c[labels] - pts_m
        dist = np.maximum(np.hypot(*d.T), 1e-9)[:, None]
        c = cluster_means(pts_m + radius_m * d / dist, labels, n)
    return c


@dataclass(frozen=True, eq=False)
class Entities:
    """What the grouping stage works on.

    Attributes
    ----------
    pos_m : (n, 2) positions, metres.
    vel_mps : (n, 2) velocities, m/s.
    is_scan : True when the entities are LiDAR scan points (their personal space is then
        shrunk by 0.5 m and the LiDAR grouping eps applies).
    """

    pos_m: np.ndarray
    vel_mps: np.ndarray
    is_scan: bool

    def __post_init__(self) -> None:
        pos, vel = np.shape(self.pos_m), np.shape(self.vel_mps)
        if len(pos) != 2 or pos[1] != 2 or pos != vel:
            raise ValueError(f"Entities need pos_m and vel_mps of shape (n, 2), got {pos}, {vel}")

    @property
    def n(self) -> int:
        """Number of entities."""
        return int(self.pos_m.shape[0])


class PedestrianPerception:
    """Perfect perception: entities are the observed pedestrians."""

    is_scan = False

    def reset(self) -> None:
        """Nothing to forget."""

    def fit_predict(self, obs: Observation) -> Entities:
        """Entities from ``obs.ped_pos_m`` and ``obs.ped_vel_mps`` ((n, 2) each)."""
        pos = np.asarray(obs.ped_pos_m, dtype=float).reshape(-1, 2)
        vel = np.asarray(obs.ped_vel_mps, dtype=float).reshape(-1, 2)
        return Entities(pos, vel, is_scan=False)


class ScanPerception:
    """LiDAR scan -> scan-point entities with velocities.

    Parameters
    ----------
    eps_m : DBSCAN radius of the low-level clustering (0.5 m, the paper's real-robot value).
    max_cluster_size_m : clusters whose bounding-box diagonal exceeds this are static
        obstacles and are dropped (3.0 m: about three pedestrians shoulder to shoulder).
    max_cluster_points : clusters with more points are dropped too (None: no limit; the
        number of points on a pedestrian grows as it gets closer, so size is the better test).
    velocity_mode : ``"true"`` uses ``Observation.scan_vel_mps`` (simulation); ``"tracking"``
        estimates velocities from cluster centroids.
    gate_m : tracking only: a centroid further than this from every previous centroid is new
        and gets zero velocity (1.0 m).
    clusterer : ``"components"`` (default) labels the scan by connected components of the
        eps-graph (:func:`planners.grouping.cluster_points`), which is exactly scikit-learn's
        DBSCAN with ``min_samples=1`` (tested) at a fraction of its per-call overhead;
        ``"sklearn"`` calls ``sklearn.cluster.DBSCAN(eps_m, min_samples=1)`` itself.

    Attributes
    ----------
    labels_ : (M,) cluster label of each point of the last scan (-1 for none yet).
    kept_ : (M,) bool, the points of the last scan that were kept.
    centroids_ : (C, 2) centroids of the last scan's clusters (tracking state).
    """

    is_scan = True

    def __init__(
        self,
        *,
        eps_m: float = 0.5,
        max_cluster_size_m: float = 3.0,
        max_cluster_points: int | None = None,
        velocity_mode: VelocityMode = "true",
        gate_m: float = 1.0,
        clusterer: str = "components",
    ) -> None:
        if clusterer not in ("components", "sklearn"):
            raise ConfigError(f"clusterer must be 'components' or 'sklearn', got {clusterer!r}")
        if not eps_m > 0:
            raise ConfigError(f"eps_m must be positive, got {eps_m}")
        if not max_cluster_size_m > 0:
            raise ConfigError(f"max_cluster_size_m must be positive, got {max_cluster_size_m}")
        if max_cluster_points is not None and max_cluster_points < 1:
            raise ConfigError(f"max_cluster_points must be >= 1, got {max_cluster_points}")
        _check_velocity_mode(velocity_mode)
        if not gate_m > 0:
            raise ConfigError(f"gate_m must be positive, got {gate_m}")
        self.eps_m = eps_m
        self.max_cluster_size_m = max_cluster_size_m
        self.max_cluster_points = max_cluster_points
        self.velocity_mode = velocity_mode
        self.gate_m = gate_m
        self.clusterer = clusterer
        self.reset()

    def reset(self) -> None:
        """Forget the tracking state (call at the start of every trial)."""
        self.labels_ = np.zeros(0, dtype=np.int64)
        self.kept_ = np.zeros(0, dtype=bool)
        self.centroids_: np.ndarray | None = None
        self._t_prev_s: float | None = None

    def fit_predict(self, obs: Observation) -> Entities:
        """Entities from ``obs.scan_m`` ((M, 2) world points; None or empty gives none).

        Raises
        ------
        ValueError
            In ``"true"`` mode when the observation has no ``scan_vel_mps``.
        """
        pts = scan_points(obs)
        labels = self._cluster(pts)
        n_clusters = int(labels.max()) + 1 if labels.size else 0
        counts = np.bincount(labels, minlength=n_clusters)
        centroids = cluster_means(pts, labels, n_clusters)
        size = cluster_diagonals(pts, labels, n_clusters)
        keep_cluster = size <= self.max_cluster_size_m
        if self.max_cluster_points is not None:
            keep_cluster &= counts <= self.max_cluster_points
        kept = keep_cluster[labels] if labels.size else np.zeros(0, dtype=bool)

        if self.velocity_mode == "true":
            vel = scan_velocities(obs, pts, "ScanPerception")
        else:
            vel = self._track(centroids, float(obs.t_s), float(obs.dt_s))[labels]
            if not labels.size:
                vel = np.zeros((0, 2))
        self.labels_, self.kept_, self.centroids_ = labels, kept, centroids
        self._t_prev_s = float(obs.t_s)
        return Entities(pts[kept], vel[kept], is_scan=True)

    def _cluster(self, pts: np.ndarray) -> np.ndarray:
        """(M,) cluster labels 0..C-1 of the (M, 2) scan points."""
        if self.clusterer == "components" or pts.shape[0] == 0:
            return cluster_points(pts, self.eps_m)
        from sklearn.cluster import DBSCAN

        raw = DBSCAN(eps=self.eps_m, min_samples=1).fit_predict(pts)
        _, labels = np.unique(raw, return_inverse=True)
        return labels.astype(np.int64)

    def _track(self, centroids: np.ndarray, t_s: float, dt_s: float) -> np.ndarray:
        """(C, 2) velocity of each cluster from its nearest previous centroid within the gate."""
        step = t_s - self._t_prev_s if self._t_prev_s is not None else dt_s
        return match_velocities(self.centroids_, centroids, step if step > 0 else dt_s,
                                self.gate_m)


class ScanPeoplePerception:
    """LiDAR scan -> one entity per person: the centre and velocity of each body in the scan.

    Parameters
    ----------
    radius_m : the bodies' radius (0.5 m: the simulator's pedestrian circles,
        :class:`planners.sim.lidar.LidarConfig`); a body is ``2 * radius_m`` wide.
    eps_m : DBSCAN radius (``min_samples=1``) of the points of one body (0.15 m: the points of
        a body a few metres away lie a few centimetres apart plus the scanner's +-0.05 m noise,
        and two shoulders 0.3 m apart stay apart even with that noise on both).
    min_points : clusters with fewer points are dropped (3: one or two points split off a
        body where a ray grazes its edge).
    max_cluster_size_m : clusters whose bounding-box diagonal exceeds this are static
        obstacles and are dropped (inf: the simulator has no walls).
    velocity_mode : ``"true"``: a body's velocity is the mean of its points'
        ``Observation.scan_vel_mps`` (the simulator's scan flow); ``"tracking"``: the finite
        difference of its centre and the nearest centre of the previous scan within
        ``gate_m``.
    gate_m : tracking only (1.0 m).
    split : how a cluster wider than a body is cut into bodies: ``"chord"`` (the chord between
        its extreme points, :func:`split_wide_clusters`) or ``"bearing"`` (its bearing span,
        :func:`split_by_bearing_span`).

    Attributes
    ----------
    labels_ : (M,) person of each point of the last scan, -1 for a dropped point.
    centres_ : (P, 2) the last scan's person centres (tracking state), metres.
    """

    is_scan = False

    def __init__(
        self,
        *,
        radius_m: float = 0.5,
        eps_m: float = 0.15,
        min_points: int = 3,
        max_cluster_size_m: float = math.inf,
        velocity_mode: VelocityMode = "true",
        gate_m: float = 1.0,
        split: SplitRule = "chord",
    ) -> None:
        if split not in SPLIT_RULES:
            raise ConfigError(f"split must be one of {', '.join(SPLIT_RULES)}, got {split!r}")
        if not radius_m > 0 or not eps_m > 0 or not gate_m > 0 or not max_cluster_size_m > 0:
            raise ConfigError("radius_m, eps_m, gate_m and max_cluster_size_m must be positive, "
                              f"got {radius_m}, {eps_m}, {gate_m}, {max_cluster_size_m}")
        if min_points < 1:
            raise ConfigError(f"min_points must be >= 1, got {min_points}")
        _check_velocity_mode(velocity_mode)
        self.radius_m = radius_m
        self.eps_m = eps_m
        self.min_points = min_points
        self.max_cluster_size_m = max_cluster_size_m
        self.velocity_mode = velocity_mode
        self.gate_m = gate_m
        self.split = split
        self.reset()

    def reset(self) -> None:
        """Forget the tracking state (call at the start of every trial)."""
        self.labels_ = np.zeros(0, dtype=np.int64)
        self.centres_: np.ndarray | None = None
        self._t_prev_s: float | None = None

    def fit_predict(self, obs: Observation) -> Entities:
        """People from ``obs.scan_m`` ((M, 2) world points; None or empty gives none).

        Raises
        ------
        ValueError
            In ``"true"`` mode when the observation has no ``scan_vel_mps`` of the scan's shape.
        """
        pts = scan_points(obs)
        vel_pts = (scan_velocities(obs, pts, "ScanPeoplePerception")
                   if self.velocity_mode == "true" else None)
        robot = np.asarray(obs.robot_pos_m, dtype=float).reshape(2)
        labels = cluster_points(pts, self.eps_m)
        n = int(labels.max()) + 1 if labels.size else 0
        keep = (np.bincount(labels, minlength=n) >= self.min_points) & (
            cluster_diagonals(pts, labels, n) <= self.max_cluster_size_m
        )
        kept = keep[labels] if labels.size else np.zeros(0, dtype=bool)
        clusters = np.unique(labels[kept], return_inverse=True)[1].reshape(-1)
        if self.split == "chord":
            person = split_wide_clusters(pts[kept], clusters, robot, 2.0 * self.radius_m)
        else:
            person = split_by_bearing_span(pts[kept], clusters, robot, self.radius_m)
        centres = fit_circle_centres(pts[kept], person, robot, self.radius_m)
        if vel_pts is not None:
            vel = cluster_means(vel_pts[kept], person, centres.shape[0])
        else:
            step = float(obs.t_s) - self._t_prev_s if self._t_prev_s is not None else 0.0
            vel = match_velocities(self.centres_, centres,
                                   step if step > 0 else float(obs.dt_s), self.gate_m)
        self.labels_ = np.full(pts.shape[0], -1, dtype=np.int64)
        self.labels_[kept] = person
        self.centres_ = centres
        self._t_prev_s = float(obs.t_s)
        return Entities(centres, vel, is_scan=False)
