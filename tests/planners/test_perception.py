"""Scan perception (clustering, static removal, tracking velocities) and perfect perception."""

from __future__ import annotations

import numpy as np
import pytest

from planners.errors import ConfigError
from planners.perception import Entities, PedestrianPerception, ScanPerception
from planners.types import Observation
from tests.factories import lidar_scan


def _obs(t_s: float, scan: np.ndarray | None, scan_vel: np.ndarray | None = None) -> Observation:
    return Observation(
        t_s=t_s,
        dt_s=0.1,
        robot_pos_m=np.zeros(2),
        robot_vel_mps=np.zeros(2),
        robot_heading_rad=0.0,
        goal_m=np.array([10.0, 0.0]),
        scan_m=scan,
        scan_vel_mps=scan_vel,
    )


def _arc(centre: np.ndarray, n: int = 30, radius: float = 0.5) -> np.ndarray:
    """The robot-facing half of a circle (what a scan from the origin sees)."""
    facing = np.arctan2(-centre[1], -centre[0])
    a = facing + np.linspace(-np.pi / 2, np.pi / 2, n)
    return centre + radius * np.stack([np.cos(a), np.sin(a)], axis=1)


def _wall(n: int = 200) -> np.ndarray:
    return np.stack([np.linspace(-5, 5, n), np.full(n, 8.0)], axis=1)


def test_clusters_and_wall_removed() -> None:
    scan = np.concatenate([_arc(np.array([3.0, 0.0])), _arc(np.array([0.0, -4.0])), _wall()])
    per = ScanPerception(velocity_mode="tracking")
    ent = per.fit_predict(_obs(0.0, scan))
    assert ent.is_scan and ent.n == 60
    np.testing.assert_array_equal(ent.pos_m, scan[:60])
    np.testing.assert_array_equal(per.labels_, np.repeat([0, 1, 2], [30, 30, 200]))
    np.testing.assert_array_equal(per.kept_, np.arange(260) < 60)
    np.testing.assert_array_equal(ent.vel_mps, 0.0)  # first scan: nothing to track yet


def test_point_count_limit() -> None:
    scan = np.concatenate([_arc(np.array([3.0, 0.0]), n=10), _arc(np.array([0.0, -4.0]), n=50)])
    ent = ScanPerception(max_cluster_points=20, velocity_mode="tracking").fit_predict(
        _obs(0.0, scan)
    )
    assert ent.n == 10


def test_tracking_velocity_of_a_moving_circle() -> None:
    per = ScanPerception(velocity_mode="tracking")
    first = _arc(np.array([3.0, 0.0]))
    static = _arc(np.array([-2.0, -3.0]))
    per.fit_predict(_obs(0.0, np.concatenate([first, static])))
    moved = first + np.array([0.0, 0.1])  # 1 m/s along +y over 0.1 s
    ent = per.fit_predict(_obs(0.1, np.concatenate([moved, static])))
    np.testing.assert_allclose(ent.vel_mps[:30], np.tile([0.0, 1.0], (30, 1)), atol=1e-9)
    np.testing.assert_allclose(ent.vel_mps[30:], 0.0, atol=1e-12)


def test_tracking_uses_elapsed_time_gate_and_reset() -> None:
    per = ScanPerception(velocity_mode="tracking", gate_m=1.0)
    arc = _arc(np.array([3.0, 0.0]))
    per.fit_predict(_obs(1.0, arc))
    ent = per.fit_predict(_obs(1.2, arc + [0.3, 0.0]))  # 0.2 s elapsed: 1.5 m/s
    np.testing.assert_allclose(ent.vel_mps, np.tile([1.5, 0.0], (30, 1)), atol=1e-9)
    ent = per.fit_predict(_obs(1.3, arc + [2.0, 0.0]))  # jumped past the gate: new track
    np.testing.assert_array_equal(ent.vel_mps, 0.0)
    per.reset()
    ent = per.fit_predict(_obs(1.4, arc + [2.1, 0.0]))
    np.testing.assert_array_equal(ent.vel_mps, 0.0)


def test_true_velocity_mode() -> None:
    scan = np.concatenate([_arc(np.array([3.0, 0.0])), _wall()])
    vel = np.concatenate([np.tile([0.4, 0.9], (30, 1)), np.zeros((200, 2))])
    ent = ScanPerception().fit_predict(_obs(0.0, scan, vel))
    np.testing.assert_array_equal(ent.vel_mps, vel[:30])
    with pytest.raises(ValueError, match="scan_vel_mps"):
        ScanPerception().fit_predict(_obs(0.0, scan))


def test_empty_scan() -> None:
    for scan in (None, np.zeros((0, 2))):
        ent = ScanPerception(velocity_mode="tracking").fit_predict(_obs(0.0, scan))
        assert ent.n == 0 and ent.vel_mps.shape == (0, 2)
    ent = ScanPerception().fit_predict(_obs(0.0, np.zeros((0, 2)), np.zeros((0, 2))))
    assert ent.n == 0


def test_pedestrian_perception() -> None:
    obs = Observation(
        t_s=0.0,
        dt_s=0.1,
        robot_pos_m=np.zeros(2),
        robot_vel_mps=np.zeros(2),
        robot_heading_rad=0.0,
        goal_m=np.ones(2),
        ped_ids=np.array([3, 4]),
        ped_pos_m=np.array([[1.0, 2.0], [3.0, 4.0]]),
        ped_vel_mps=np.array([[0.5, 0.0], [0.0, -1.0]]),
    )
    ent = PedestrianPerception().fit_predict(obs)
    assert not ent.is_scan and ent.n == 2
    np.testing.assert_array_equal(ent.vel_mps, obs.ped_vel_mps)


def test_validation() -> None:
    with pytest.raises(ConfigError, match="velocity_mode"):
        ScanPerception(velocity_mode="flow")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="eps_m"):
        ScanPerception(eps_m=0.0)
    with pytest.raises(ValueError, match="shape"):
        Entities(np.zeros((2, 2)), np.zeros((3, 2)), is_scan=False)


def test_scan_to_pentagon_of_one_pedestrian() -> None:
    from planners.grouping import GroupingParams, group_labels
    from planners.representations import visible_edge_pentagons

    rng = np.random.default_rng(4)
    ped, vel = np.array([[4.0, 0.0]]), np.array([[0.0, 1.0]])
    scan, scan_vel = lidar_scan(np.zeros(2), ped, vel, rng)
    ent = ScanPerception().fit_predict(_obs(0.0, scan, scan_vel))
    labels = group_labels(ent.pos_m, ent.vel_mps, GroupingParams.for_scene("eth", lidar=True))
    assert labels.max() == 0  # one pedestrian, one group
    pent, keys = visible_edge_pentagons(
        np.zeros(2), ent.pos_m, ent.vel_mps, labels, egg_offset_m=0.5
    )
    p_l, p_c, p_r = pent[0, :3]
    assert 3.0 < p_c[0] < 3.6 and abs(p_c[1]) < 0.3  # in front of the near surface
    assert p_l[1] > 0.4 and p_r[1] < -0.4  # spans the pedestrian's width
    assert np.all(pent[0, 3:, 0] > pent[0, [2, 0], 0])  # offset behind, away from the robot


@pytest.mark.parametrize("velocity_mode", ["true", "tracking"])
def test_sklearn_clusterer_gives_the_same_entities(velocity_mode: str) -> None:
    """scikit-learn's DBSCAN and the components clusterer agree on crowded scans."""
    rng = np.random.default_rng(3)
    fast = ScanPerception(velocity_mode=velocity_mode)
    ref = ScanPerception(velocity_mode=velocity_mode, clusterer="sklearn")
    for step in range(5):
        pos = rng.uniform(-6, 6, size=(30, 2))
        pos = pos[np.hypot(*pos.T) > 1.0]
        vel = rng.normal(0, 1, size=pos.shape)
        scan, scan_vel = lidar_scan(np.zeros(2), pos, vel, rng)
        obs = _obs(0.1 * step, scan, scan_vel)
        a, b = fast.fit_predict(obs), ref.fit_predict(obs)
        np.testing.assert_array_equal(fast.labels_, ref.labels_)
        np.testing.assert_allclose(a.pos_m, b.pos_m)
        np.testing.assert_allclose(a.vel_mps, b.vel_mps)
    assert fast.labels_.max() >= 5  # a crowd, not one blob


def test_unknown_clusterer() -> None:
    with pytest.raises(ConfigError, match="clusterer"):
        ScanPerception(clusterer="kmeans")
