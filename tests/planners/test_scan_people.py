"""People from a LiDAR scan (edge-MPC's LiDAR default): one entity per body, not per point."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.cluster import DBSCAN

from planners.config import PipelineConfig
from planners.errors import ConfigError
from planners.grouping import cluster_points
from planners.perception import (
    ScanPeoplePerception,
    fit_circle_centres,
    match_velocities,
    split_by_bearing_span,
    split_wide_clusters,
)
from planners.registry import get_spec, make_planner
from planners.sim.lidar import simulate_scan
from planners.stages import StageContext
from planners.types import Observation


def _obs(
    t_s: float, scan: np.ndarray, scan_vel: np.ndarray | None, robot: np.ndarray | None = None
) -> Observation:
    return Observation(
        t_s=t_s, dt_s=0.1, robot_pos_m=np.zeros(2) if robot is None else robot,
        robot_vel_mps=np.zeros(2), robot_heading_rad=0.0, goal_m=np.array([10.0, 0.0]),
        scan_m=scan, scan_vel_mps=scan_vel,
    )


def _pair(distance_m: float, spacing_m: float) -> np.ndarray:
    """Two people side by side across the robot's line of sight, ``distance_m`` ahead."""
    return np.array([[distance_m, -spacing_m / 2], [distance_m, spacing_m / 2]])


@pytest.mark.parametrize("distance_m", [1.5, 3.0, 6.0])
def test_two_people_side_by_side_0_8_m_apart_stay_two(distance_m: float) -> None:
    """Circles of radius 0.25 m (shoulders), centres 0.8 m apart (a 0.3 m gap), sampled as the
    simulator samples them (0.25 deg rays, +-0.05 m noise): DBSCAN at 0.15 m keeps them apart
    in every one of 20 noisy scans, and each centre is found within 5 cm."""
    peds = _pair(distance_m, 0.8)
    vel = np.array([[0.0, 1.0], [1.2, 0.0]])
    rng = np.random.default_rng(7)
    per = ScanPeoplePerception(radius_m=0.25)
    for _ in range(20):
        scan, hit = simulate_scan(np.zeros(2), peds, radius_m=0.25, rng=rng)
        # the clustering is scikit-learn's DBSCAN (min_samples=1): the same partition
        ours = cluster_points(scan, per.eps_m)
        theirs = DBSCAN(eps=per.eps_m, min_samples=1).fit_predict(scan)
        assert np.unique(np.stack([ours, theirs], axis=1), axis=0).shape[0] == ours.max() + 1
        ent = per.fit_predict(_obs(0.0, scan, vel[hit]))
        assert ent.n == 2 and not ent.is_scan
        order = np.argsort(ent.pos_m[:, 1])
        np.testing.assert_allclose(ent.pos_m[order], peds, atol=0.05)
        # the velocity of each body is the mean of its points' (all the person's own)
        np.testing.assert_allclose(ent.vel_mps[order], vel, atol=1e-12)
        assert set(per.labels_[hit == 0]) | set(per.labels_[hit == 1]) <= {-1, 0, 1}


def test_one_point_per_body_not_per_point() -> None:
    """One person 2 m ahead is some 60 scan points and one entity at its circle centre."""
    centre = np.array([[2.0, 0.5]])
    scan, hit = simulate_scan(np.zeros(2), centre, rng=np.random.default_rng(0))
    assert scan.shape[0] > 50
    ent = ScanPeoplePerception().fit_predict(_obs(0.0, scan, np.tile([[0.5, 0.0]], (len(hit), 1))))
    assert ent.n == 1
    np.testing.assert_allclose(ent.pos_m, centre, atol=0.04)
    np.testing.assert_allclose(ent.vel_mps, [[0.5, 0.0]])


def test_overlapping_simulated_bodies_are_split() -> None:
    """The simulator's people are 0.5 m circles: two walking 0.8 m apart overlap and give one
    contiguous arc (one DBSCAN cluster) about 1.8 m wide, which is split into two bodies."""
    peds = _pair(3.0, 0.8)
    scan, hit = simulate_scan(np.zeros(2), peds, rng=np.random.default_rng(3))
    assert cluster_points(scan, 0.15).max() == 0  # one cluster
    ent = ScanPeoplePerception().fit_predict(_obs(0.0, scan, np.zeros_like(scan)))
    assert ent.n == 2
    np.testing.assert_allclose(ent.pos_m[np.argsort(ent.pos_m[:, 1])], peds, atol=0.1)


def test_split_wide_clusters_by_hand() -> None:
    """Points at bearings -30..30 deg, 2 m away: chord 2 m -> two bodies of 1 m (split at 0
    deg); a 0.6 m-wide cluster stays one."""
    ang = np.deg2rad(np.array([-30.0, -20.0, -5.0, 5.0, 20.0, 30.0]))
    wide = 2.0 * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    narrow = np.array([[5.0, -0.3], [5.0, 0.0], [5.0, 0.3]])
    pts = np.concatenate([wide, narrow])
    labels = np.array([0, 0, 0, 0, 0, 0, 1, 1, 1])
    out = split_wide_clusters(pts, labels, np.zeros(2), 1.0)
    np.testing.assert_array_equal(out, [0, 0, 0, 1, 1, 1, 2, 2, 2])
    # 0.6 m wide at a 0.5 m body: round(1.2) = 1 body; at 0.25 m: round(2.4) = 2
    assert split_wide_clusters(narrow, np.zeros(3, np.int64), np.zeros(2), 0.5).max() == 0
    assert split_wide_clusters(narrow, np.zeros(3, np.int64), np.zeros(2), 0.25).max() == 1


def test_split_by_bearing_span_counts_people_around_the_robot() -> None:
    """Six people in a ring 0.95 m around the robot: their circles (0.5 m) overlap into one
    closed ring of points, whose chord says one body; the bearing span (2 pi, a body 0.95 m
    away spans 2 asin(0.5 / 0.95) = 63 deg) says six, each found within 0.45 m."""
    ang = np.deg2rad(np.arange(0.0, 360.0, 60.0))
    ring = 0.95 * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    scan, _ = simulate_scan(np.zeros(2), ring, rng=np.random.default_rng(2))
    assert cluster_points(scan, 0.15).max() == 0  # one cluster
    labels = np.zeros(scan.shape[0], np.int64)
    assert split_wide_clusters(scan, labels, np.zeros(2), 1.0).max() == 0
    assert split_by_bearing_span(scan, labels, np.zeros(2), 0.5).max() == 5
    ent = ScanPeoplePerception(split="bearing").fit_predict(_obs(0.0, scan, np.zeros_like(scan)))
    assert ent.n == 6
    assert max(np.hypot(*(ent.pos_m - p).T).min() for p in ring) < 0.45
    # hand-computed: 1 m away, bearings -40..40 deg: span 80 deg / 2 asin(0.5 / 1.5) = 2.06 -> 2
    a = np.deg2rad(np.array([-40.0, -20.0, -1.0, 1.0, 20.0, 40.0]))
    pts = np.stack([np.cos(a), np.sin(a)], axis=1)
    np.testing.assert_array_equal(
        split_by_bearing_span(pts, np.zeros(6, np.int64), np.zeros(2), 0.5), [0, 0, 0, 1, 1, 1])


def test_fit_circle_centres_recovers_the_circle_behind_an_arc() -> None:
    """Noise-free arcs (a quarter circle; the robot-facing half) of radius 0.5 m: the fitted
    centre is the circle's, where the centroid is 0.3 m short of it."""
    robot = np.array([1.0, 1.0])
    c1, c2 = np.array([4.0, 1.0]), np.array([1.0, -2.0])
    a1 = np.pi + np.linspace(-np.pi / 4, np.pi / 4, 40)
    a2 = np.pi / 2 + np.linspace(-np.pi / 2, np.pi / 2, 40)
    pts = np.concatenate([c1 + 0.5 * np.stack([np.cos(a1), np.sin(a1)], 1),
                          c2 + 0.5 * np.stack([np.cos(a2), np.sin(a2)], 1)])
    labels = np.repeat([0, 1], 40)
    centres = fit_circle_centres(pts, labels, robot, 0.5, n_iter=50)
    np.testing.assert_allclose(centres, [c1, c2], atol=1e-3)
    assert np.hypot(*(pts[40:].mean(axis=0) - c2)) > 0.3


def test_tracking_velocity_from_the_centres() -> None:
    """Without simulator velocities: a body that moved 0.12 m in 0.1 s walks at 1.2 m/s."""
    per = ScanPeoplePerception(velocity_mode="tracking")
    before = np.array([[3.0, 0.0]])
    after = before + [[0.0, 0.12]]
    scan0, _ = simulate_scan(np.zeros(2), before)
    scan1, _ = simulate_scan(np.zeros(2), after)
    assert np.allclose(per.fit_predict(_obs(0.0, scan0, None)).vel_mps, 0.0)
    ent = per.fit_predict(_obs(0.1, scan1, None))
    np.testing.assert_allclose(ent.vel_mps, [[0.0, 1.2]], atol=0.02)
    # a match beyond the gate is a new track with zero velocity
    np.testing.assert_array_equal(match_velocities(before, before + 2.0, 0.1, 1.0), [[0.0, 0.0]])


def test_edge_points_are_dropped_and_bad_options_rejected() -> None:
    scan = np.array([[3.0, 0.0], [3.0, 0.05]])  # two points: a grazing ray, not a body
    assert ScanPeoplePerception().fit_predict(_obs(0.0, scan, np.zeros((2, 2)))).n == 0
    assert ScanPeoplePerception().fit_predict(_obs(0.0, np.zeros((0, 2)), np.zeros((0, 2)))).n == 0
    with pytest.raises(ValueError, match="scan_vel_mps"):
        ScanPeoplePerception().fit_predict(_obs(0.0, scan, None))
    with pytest.raises(ConfigError):
        ScanPeoplePerception(eps_m=0.0)
    with pytest.raises(ConfigError):
        ScanPeoplePerception(min_points=0)
    with pytest.raises(ConfigError, match="split"):
        ScanPeoplePerception(split="kmeans")  # type: ignore[arg-type]
    with pytest.raises(ConfigError):
        PipelineConfig(scan_person_eps_m=-1.0)


def test_edge_mpc_sees_people_with_lidar_and_edge_mpc_pure_keeps_the_points() -> None:
    assert get_spec("edge-mpc").stage_names()["perception"] == "pedestrians+scan-people"
    assert get_spec("edge-mpc-pure").stage_names()["perception"] == "pedestrians+scan-points"
    cfg = PipelineConfig()
    people = StageContext("univ", "lidar", 0.1, cfg, people_from_scan=True)
    points = StageContext("univ", "lidar", 0.1, cfg)
    assert people.egg().offset_m == 0.0 and points.egg().offset_m == 0.5
    # one LiDAR step of edge-mpc: entities are the two people, not their ~100 points
    planner = make_planner("edge-mpc")
    planner.reset(scene="eth", goal_m=np.array([6.0, 0.0]), dt_s=0.1)
    peds = _pair(2.5, 1.2)
    scan, hit = simulate_scan(np.zeros(2), peds, rng=np.random.default_rng(1))
    vel = np.array([[-1.0, 0.0], [-1.0, 0.0]])[hit]
    planner.act(_obs(0.0, scan, vel))
    stage = planner._modes["lidar"].perception  # the stage built for the trial
    assert isinstance(stage, ScanPeoplePerception) and stage.centres_ is not None
    assert stage.centres_.shape == (2, 2)
