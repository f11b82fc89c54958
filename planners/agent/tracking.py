"""People from the 2D scan, on the robot (REFERENCE §1.1).

:class:`ScanTracker` runs :class:`planners.perception.ScanPerception` in its ``tracking``
mode: the scan is clustered (DBSCAN, ``min_samples=1``, eps 0.5 m), clusters wider than
``max_cluster_size_m`` (walls, furniture) are dropped, and each cluster's centroid is matched
to the nearest centroid of the previous scan within ``gate_m``; the velocity of every point of
a cluster is that finite difference over the time between the scans. On top of that it keeps
identities: each kept cluster is a *person* whose id carries over from the matched centroid of
the previous scan (nearest first, one person per previous id; an unmatched cluster gets a new
id). A person is the cluster centroid with the cluster's velocity.

Both outputs are used: the kept scan points with their velocities feed a LiDAR planner
(``edge-mpc``) as ``Observation.scan_m`` / ``scan_vel_mps``; the people feed a planner on
tracked pedestrians (``crowdattn-rl``) as ``Observation.ped_*``. Several
people walking shoulder to shoulder form one cluster and so one person, as on the robot.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from planners.agent.backends.base import People
from planners.perception import ScanPerception
from planners.types import Observation

__all__ = ["ScanTracker", "TrackedScan"]


@dataclass(frozen=True, eq=False)
class TrackedScan:
    """One scan after perception.

    Attributes
    ----------
    points_m : (M, 2) kept scan points (clusters no wider than the size limit).
    point_vel_mps : (M, 2) the velocity of each point's cluster.
    people : one person per kept cluster (centroid, cluster velocity, track id).
    """

    points_m: np.ndarray
    point_vel_mps: np.ndarray
    people: People


class ScanTracker:
    """Scan -> kept points with velocities and tracked people (see the module docstring).

    Parameters
    ----------
    eps_m : DBSCAN radius (0.5 m).
    max_cluster_size_m : wider clusters are dropped as static obstacles (3.0 m).
    gate_m : a centroid farther than this from every previous one starts a new track (1.0 m).
    """

    def __init__(self, *, eps_m: float = 0.5, max_cluster_size_m: float = 3.0,
                 gate_m: float = 1.0) -> None:
        self.gate_m = gate_m
        self._perception = ScanPerception(
            eps_m=eps_m, max_cluster_size_m=max_cluster_size_m, velocity_mode="tracking",
            gate_m=gate_m,
        )
        self.reset()

    def reset(self) -> None:
        """Forget every track (call at the start of a run)."""
        self._perception.reset()
        self._prev_xy = np.zeros((0, 2))
        self._prev_ids = np.zeros(0, dtype=np.int64)
        self._next_id = 1

    def _assign_ids(self, centroids: np.ndarray) -> np.ndarray:
        """(C,) ids of ``centroids`` (C, 2): nearest previous track within the gate, each
        previous id used once (closest pairs first); the others get new ids."""
        n = centroids.shape[0]
        ids = np.full(n, -1, dtype=np.int64)
        if n and self._prev_xy.shape[0]:
            dist, idx = cKDTree(self._prev_xy).query(centroids, distance_upper_bound=self.gate_m)
            taken: set[int] = set()
            for i in np.argsort(dist, kind="stable"):
                if np.isfinite(dist[i]) and int(idx[i]) not in taken:
                    taken.add(int(idx[i]))
                    ids[i] = self._prev_ids[idx[i]]
        fresh = ids < 0
        ids[fresh] = np.arange(self._next_id, self._next_id + int(fresh.sum()))
        self._next_id += int(fresh.sum())
        return ids

    def update(self, scan_m: np.ndarray | None, *, t_s: float, dt_s: float,
               robot_pose: np.ndarray) -> TrackedScan:
        """Perceive one scan ((M, 2) world points, or None) taken at ``t_s``."""
        pose = np.asarray(robot_pose, float)
        obs = Observation(
            t_s=float(t_s), dt_s=float(dt_s), robot_pos_m=pose[:2], robot_vel_mps=np.zeros(2),
            robot_heading_rad=float(pose[2]), goal_m=pose[:2], scan_m=scan_m,
        )
        entities = self._perception.fit_predict(obs)
        labels = self._perception.labels_[self._perception.kept_]
        kept_clusters, first = np.unique(labels, return_index=True)
        assert self._perception.centroids_ is not None
        centroids = self._perception.centroids_[kept_clusters].reshape(-1, 2)
        vel = entities.vel_mps[first].reshape(-1, 2)
        ids = self._assign_ids(centroids)
        self._prev_xy, self._prev_ids = centroids, ids
        return TrackedScan(entities.pos_m, entities.vel_mps, People(ids, centroids, vel))
