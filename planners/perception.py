"""Perception stage: an observation -> entities (positions and velocities) to be grouped.

:class:`PedestrianPerception` is perfect perception: the entities are the pedestrians.
:class:`ScanPerception` turns a 2D LiDAR scan into entities, one per scan point
(REFERENCE.md §1.1): the scan is clustered by DBSCAN (``min_samples=1``, eps 0.5 m), clusters
larger than a size limit (static obstacles such as walls) are dropped, and each point gets a
velocity, either the simulator's per-point velocity (``velocity_mode="true"``) or by tracking
(``"tracking"``): each cluster centroid is matched to the nearest centroid of the previous scan
within a gate, and the finite difference over the time step is the velocity of all its points.

Its speed (scan -> entities -> groups -> pentagons) is measured by ``crowdnav speed``
(:mod:`analysis.benchmarks.perception`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.spatial import cKDTree

from planners.errors import ConfigError
from planners.grouping import cluster_points
from planners.types import Observation

VelocityMode = Literal["true", "tracking"]
VELOCITY_MODES: tuple[str, ...] = ("true", "tracking")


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
        if velocity_mode not in VELOCITY_MODES:
            raise ConfigError(
                f"velocity_mode must be one of {', '.join(VELOCITY_MODES)}, got {velocity_mode!r}"
            )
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
        pts = (
            np.zeros((0, 2))
            if obs.scan_m is None
            else np.asarray(obs.scan_m, dtype=float).reshape(-1, 2)
        )
        labels = self._cluster(pts)
        n_clusters = int(labels.max()) + 1 if labels.size else 0
        counts = np.bincount(labels, minlength=n_clusters)
        centroids = np.zeros((n_clusters, 2))
        if n_clusters:
            centroids[:, 0] = np.bincount(labels, pts[:, 0], n_clusters) / counts
            centroids[:, 1] = np.bincount(labels, pts[:, 1], n_clusters) / counts
        lo = np.full((n_clusters, 2), np.inf)
        hi = np.full((n_clusters, 2), -np.inf)
        np.minimum.at(lo, labels, pts)
        np.maximum.at(hi, labels, pts)
        size = np.hypot(*(hi - lo).T) if n_clusters else np.zeros(0)
        keep_cluster = size <= self.max_cluster_size_m
        if self.max_cluster_points is not None:
            keep_cluster &= counts <= self.max_cluster_points
        kept = keep_cluster[labels] if labels.size else np.zeros(0, dtype=bool)

        if self.velocity_mode == "true":
            if obs.scan_vel_mps is None:
                raise ValueError(
                    "ScanPerception(velocity_mode='true') needs Observation.scan_vel_mps; "
                    "use velocity_mode='tracking' for scans without per-point velocities"
                )
            vel = np.asarray(obs.scan_vel_mps, dtype=float).reshape(-1, 2)
            if vel.shape != pts.shape:
                raise ValueError(f"scan_vel_mps {vel.shape} does not match scan_m {pts.shape}")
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
        vel = np.zeros_like(centroids)
        prev = self.centroids_
        if prev is None or prev.shape[0] == 0 or centroids.shape[0] == 0:
            return vel
        step = t_s - self._t_prev_s if self._t_prev_s is not None else dt_s
        if not step > 0:
            step = dt_s
        dist, idx = cKDTree(prev).query(centroids, distance_upper_bound=self.gate_m)
        hit = np.isfinite(dist)
        vel[hit] = (centroids[hit] - prev[idx[hit]]) / step
        return vel
