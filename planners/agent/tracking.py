"""People from the 2D scan, on the robot (REFERENCE §1.1).

:class:`ScanTracker` runs :class:`planners.perception.ScanPerception` in its ``tracking``
mode: the scan is clustered (DBSCAN, ``min_samples=1``, eps 0.5 m), clusters wider than
``max_cluster_size_m`` (walls, furniture) are dropped, and each cluster's centroid is matched
to the nearest centroid of the previous scan within ``gate_m``; the velocity of every point of
a cluster is that finite difference over the time between the scans. On top of that it keeps
identities: each kept cluster is a *person* whose id carries over from the matched centroid of
the previous scan (nearest first, one person per previous id; an unmatched cluster gets a new
id). A person is the cluster centroid with the cluster's velocity.

:class:`CameraTracker` is the other people source of the sim field: the simulator's true people
seen through a camera (:func:`planners.camera.detect`: field of view along the heading, range,
noise, dropouts) and tracked the same way (nearest previous track within the gate keeps its id;
with ``p_id_switch`` a track restarts under a new id), the velocity an exponential average of
the finite differences of a track's detections (a new track: zero). A track missed for more
than ``max_missed`` frames is forgotten. This is what the field robot's crowdattn-rl runs on
(REFERENCE §5: camera detection and tracking).

Both outputs of the scan tracker are used: the kept scan points with their velocities feed a
LiDAR planner (``edge-mpc``) as ``Observation.scan_m`` / ``scan_vel_mps``; the people feed a
planner on tracked pedestrians (``crowdattn-rl``) as ``Observation.ped_*`` (unless the robot
has a people tracker of its own: a camera, or the ROS 2 people topic). Several people walking
shoulder to shoulder form one cluster and so one person, as on the robot.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from planners.agent.backends.base import People
from planners.camera import CameraConfig, detect
from planners.perception import ScanPerception
from planners.types import Observation

__all__ = ["CameraTracker", "ScanTracker", "TrackedScan", "match_tracks"]


def match_tracks(prev_xy: np.ndarray, prev_ids: np.ndarray, xy: np.ndarray, *, gate_m: float,
                 next_id: int) -> tuple[np.ndarray, int]:
    """Ids for the detections ``xy`` (C, 2): the nearest previous track (``prev_xy`` (T, 2),
    ids ``prev_ids`` (T,)) within ``gate_m``, each previous id used once (closest pairs first);
    the others get new ids from ``next_id`` on. Returns ``(ids (C,), next free id)``."""
    n = xy.shape[0]
    ids = np.full(n, -1, dtype=np.int64)
    if n and prev_xy.shape[0]:
        dist, idx = cKDTree(prev_xy).query(xy, distance_upper_bound=gate_m)
        taken: set[int] = set()
        for i in np.argsort(dist, kind="stable"):
            if np.isfinite(dist[i]) and int(idx[i]) not in taken:
                taken.add(int(idx[i]))
                ids[i] = prev_ids[idx[i]]
    fresh = ids < 0
    ids[fresh] = np.arange(next_id, next_id + int(fresh.sum()))
    return ids, next_id + int(fresh.sum())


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
        """(C,) ids of ``centroids`` (C, 2) (:func:`match_tracks`)."""
        ids, self._next_id = match_tracks(self._prev_xy, self._prev_ids, centroids,
                                          gate_m=self.gate_m, next_id=self._next_id)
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


class CameraTracker:
    """True people -> camera detections -> tracked people (see the module docstring).

    Parameters
    ----------
    camera : the detector (:class:`planners.camera.CameraConfig`).
    rng : the detector's noise source (the run's, so the seed decides the run).
    gate_m : a detection farther than this from every live track starts a new one (1.0 m).
    smoothing : weight of the newest finite difference in a track's velocity (0.5).
    max_missed : frames a track may go undetected before it is forgotten (5).
    """

    def __init__(self, camera: CameraConfig, rng: np.random.Generator, *, gate_m: float = 1.0,
                 smoothing: float = 0.5, max_missed: int = 5) -> None:
        if not 0.0 < smoothing <= 1.0:
            raise ValueError(f"smoothing must be in (0, 1], got {smoothing}")
        self.camera = camera
        self.rng = rng
        self.gate_m = gate_m
        self.smoothing = smoothing
        self.max_missed = max_missed
        self.reset()

    def reset(self) -> None:
        """Forget every track (call at the start of a run)."""
        self._xy = np.zeros((0, 2))
        self._vel = np.zeros((0, 2))
        self._ids = np.zeros(0, dtype=np.int64)
        self._missed = np.zeros(0, dtype=np.int64)
        self._t = np.zeros(0)
        self._next_id = 1

    def update(self, truth: People, *, t_s: float, robot_pose: np.ndarray) -> People:
        """One camera frame at ``t_s`` of the true people ``truth`` from ``robot_pose``
        (x, y, heading); returns the people detected in this frame, with track ids."""
        pose = np.asarray(robot_pose, float)
        seen, pos = detect(truth.pos_m[None], np.ones((1, truth.n), bool), pose[None, :2],
                           pose[None, 2], config=self.camera, rng=self.rng)
        xy = pos[0][seen[0]]
        ids, self._next_id = match_tracks(self._xy, self._ids, xy, gate_m=self.gate_m,
                                          next_id=self._next_id)
        matched = np.isin(self._ids, ids)  # a switched track's old id ends here too
        switch = np.asarray(self.rng.random(ids.shape[0]) < self.camera.p_id_switch)
        n_switch = int(np.count_nonzero(switch))
        ids[switch] = np.arange(self._next_id, self._next_id + n_switch)
        self._next_id += n_switch
        vel = np.zeros_like(xy)
        known = {int(k): j for j, k in enumerate(self._ids)}
        for j, k in enumerate(ids):
            old = known.get(int(k))
            if old is None:
                continue
            dt = t_s - self._t[old]
            if dt > 0:
                fd = (xy[j] - self._xy[old]) / dt
                vel[j] = self.smoothing * fd + (1.0 - self.smoothing) * self._vel[old]
        # keep the detected tracks and, for up to max_missed frames, the missed ones
        keep = ~matched & (self._missed < self.max_missed)
        self._xy = np.vstack([xy, self._xy[keep]])
        self._vel = np.vstack([vel, self._vel[keep]])
        self._ids = np.r_[ids, self._ids[keep]]
        self._missed = np.r_[np.zeros(ids.shape[0], np.int64), self._missed[keep] + 1]
        self._t = np.r_[np.full(ids.shape[0], float(t_s)), self._t[keep]]
        return People(ids.copy(), xy.copy(), vel)
