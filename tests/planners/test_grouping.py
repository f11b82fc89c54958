"""Nested-DBSCAN grouping, checked against scikit-learn's DBSCAN run pass by pass."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.cluster import DBSCAN

from planners.errors import ConfigError
from planners.grouping import (
    GroupingParams,
    _components_cells,
    _components_grid,
    _components_pairs,
    cluster_points,
    direction_speed_features,
    group_labels,
    groups_from_labels,
)


def sklearn_nested(pos: np.ndarray, vel: np.ndarray, p: GroupingParams) -> np.ndarray:
    """The reference procedure: DBSCAN(min_samples=1) inside each cluster of the last pass."""
    direction, speed = direction_speed_features(vel, p.slow_mps)
    labels = np.zeros(pos.shape[0], dtype=int)
    for feat, eps in ((direction, p.direction_eps), (speed[:, None], p.speed_mps), (pos, p.pos_m)):
        new = np.full(pos.shape[0], -1)
        nxt = 0
        for lab in np.unique(labels):
            idx = labels == lab
            sub = DBSCAN(eps=eps, min_samples=1, algorithm="kd_tree").fit_predict(feat[idx])
            new[idx] = sub + nxt
            nxt += sub.max() + 1
        labels = new
    return labels


def same_partition(a: np.ndarray, b: np.ndarray) -> bool:
    pairs = np.unique(np.stack([a, b], axis=1), axis=0)
    return len(pairs) == len(np.unique(a)) == len(np.unique(b))


def random_crowd(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    pos = rng.uniform(0, rng.uniform(2, 15), size=(n, 2))
    base = rng.uniform(-np.pi, np.pi, size=3)
    heading = rng.choice(base, n) + rng.normal(0, 0.3, n)
    speed = rng.choice([rng.uniform(0, 0.6), rng.uniform(0.4, 2.5)], n) + rng.normal(0, 0.3, n)
    vel = np.abs(speed)[:, None] * np.stack([np.cos(heading), np.sin(heading)], axis=1)
    return pos, vel


@pytest.mark.parametrize("scene", ["eth", "univ"])
@pytest.mark.parametrize("lidar", [False, True])
def test_matches_sklearn_nested_passes(scene: str, lidar: bool) -> None:
    rng = np.random.default_rng([len(scene), int(lidar)])
    params = GroupingParams.for_scene(scene, lidar=lidar)
    for _ in range(20):
        pos, vel = random_crowd(rng, int(rng.integers(1, 40)))
        ours = group_labels(pos, vel, params)
        ref = sklearn_nested(pos, vel, params)
        assert same_partition(ours, ref)
        assert ours.min() == 0 and set(ours) == set(range(ours.max() + 1))


def test_matches_sklearn_with_wide_angle() -> None:
    # eps >= 1 takes the general path (zero vectors then join slow-moving unit vectors)
    rng = np.random.default_rng(7)
    params = GroupingParams(angle_deg=70.0)
    for _ in range(12):
        pos, vel = random_crowd(rng, int(rng.integers(1, 40)))
        assert same_partition(group_labels(pos, vel, params), sklearn_nested(pos, vel, params))


def test_direction_wraps_around_pi() -> None:
    # headings 170 and -170 deg are 20 deg apart: one group
    h = np.deg2rad([170.0, -170.0])
    vel = np.stack([np.cos(h), np.sin(h)], axis=1)
    pos = np.array([[0.0, 0.0], [1.0, 0.0]])
    np.testing.assert_array_equal(group_labels(pos, vel), [0, 0])


def test_nested_is_not_the_intersection_of_graphs() -> None:
    # directions 0, 25, 50 deg chain into one direction cluster; inside it, speeds {1.0, 1.9}
    # and {3.0} split; a and c then group by position although their directions differ by 50
    # deg (an intersection of the three graphs would keep them apart).
    h = np.deg2rad([0.0, 25.0, 50.0])
    s = np.array([1.0, 3.0, 1.9])
    vel = s[:, None] * np.stack([np.cos(h), np.sin(h)], axis=1)
    pos = np.array([[0.0, 0.0], [0.5, 0.0], [1.0, 0.0]])
    labels = group_labels(pos, vel)
    np.testing.assert_array_equal(labels, [0, 1, 0])
    assert same_partition(labels, sklearn_nested(pos, vel, GroupingParams()))


def test_opposite_groups_split_and_pairs_join() -> None:
    pos = np.array([[0, 0], [1.2, 0], [0, 1.0], [1.2, 1.0], [10, 10], [11, 10]], float)
    vel = np.array([[1.2, 0], [1.2, 0.05], [-1.2, 0], [-1.1, 0], [0, 1.0], [0, 1.0]])
    labels = group_labels(pos, vel)
    np.testing.assert_array_equal(labels, [0, 0, 1, 1, 2, 2])
    assert [g.tolist() for g in groups_from_labels(labels)] == [[0, 1], [2, 3], [4, 5]]


def test_speed_and_position_split() -> None:
    pos = np.array([[0, 0], [1, 0], [2, 0], [6.5, 0]], float)
    vel = np.array([[0.6, 0], [2.0, 0], [0.7, 0], [0.7, 0]])  # speed gap 1.4 > 1.0
    np.testing.assert_array_equal(group_labels(pos, vel), [0, 1, 0, 2])


def test_slow_entities_group_among_themselves() -> None:
    pos = np.array([[0, 0], [0.5, 0], [1.0, 0], [8.0, 0]], float)
    vel = np.array([[0.3, 0], [-0.2, 0.1], [1.0, 0], [0, 0]])
    # 0 and 1 are slow (any direction) and close; 2 moves; 3 is slow but far
    np.testing.assert_array_equal(group_labels(pos, vel), [0, 0, 1, 2])
    direction, speed = direction_speed_features(vel)
    np.testing.assert_array_equal(direction[[0, 1, 3]], 0.0)
    np.testing.assert_allclose(speed, [0, 0, 1.0, 0])
    np.testing.assert_allclose(direction[2], [1.0, 0.0])


def test_univ_parameters_split_what_eth_joins() -> None:
    pos = np.array([[0.0, 0.0], [1.8, 0.0]])
    vel = np.array([[1.0, 0.0], [1.0, 0.0]])
    np.testing.assert_array_equal(group_labels(pos, vel, GroupingParams.for_scene("eth")), [0, 0])
    np.testing.assert_array_equal(group_labels(pos, vel, GroupingParams.for_scene("univ")), [0, 1])


def test_for_scene_values_and_validation() -> None:
    assert GroupingParams.for_scene("zara1") == GroupingParams(30.0, 1.0, 2.0, 0.5)
    assert GroupingParams.for_scene("UNIV") == GroupingParams(15.0, 0.5, 1.5, 0.5)
    assert GroupingParams.for_scene("hotel", lidar=True).pos_m == 1.5
    assert GroupingParams.for_scene("univ", lidar=True).pos_m == 1.0
    assert GroupingParams().direction_eps == pytest.approx(np.pi / 6)
    with pytest.raises(ConfigError, match="pos_m"):
        GroupingParams(pos_m=0.0)
    with pytest.raises(ConfigError, match="slow_mps"):
        GroupingParams(slow_mps=-1.0)


def test_empty_and_shape_errors() -> None:
    assert group_labels(np.zeros((0, 2)), np.zeros((0, 2))).shape == (0,)
    assert groups_from_labels(np.zeros(0, dtype=int)) == []
    with pytest.raises(ValueError, match="same shape"):
        group_labels(np.zeros((3, 2)), np.zeros((2, 2)))


def test_cluster_points_matches_sklearn() -> None:
    rng = np.random.default_rng(11)
    for _ in range(20):
        pts = rng.uniform(0, rng.uniform(1, 20), size=(int(rng.integers(1, 400)), 2))
        ours = cluster_points(pts, 0.5)
        ref = DBSCAN(eps=0.5, min_samples=1, algorithm="kd_tree").fit_predict(pts)
        assert same_partition(ours, ref)
    assert cluster_points(np.zeros((0, 2)), 0.5).shape == (0,)
    np.testing.assert_array_equal(
        cluster_points(np.array([[5.0, 5], [0, 0], [5.4, 5]]), 0.5), [0, 1, 0]
    )


def test_grid_and_pair_searches_match_sklearn_within_labels() -> None:
    rng = np.random.default_rng(23)
    for _ in range(12):
        n = int(rng.integers(128, 500))
        pts = rng.uniform(0, rng.uniform(1, 25), size=(n, 2))
        within = rng.integers(0, int(rng.integers(1, 4)), n)
        eps = float(rng.uniform(0.2, 2.0))
        ref = np.full(n, -1)
        for lab in np.unique(within):
            idx = within == lab
            sub = DBSCAN(eps=eps, min_samples=1, algorithm="kd_tree").fit_predict(pts[idx])
            ref[idx] = sub + ref.max() + 1
        grid = _components_grid(pts, eps, within)
        assert grid is not None
        assert same_partition(grid, ref)
        assert same_partition(_components_pairs(pts, eps, within), ref)
        cells = _components_cells(pts, eps, within)
        assert cells is not None
        assert same_partition(cells, ref)


def test_cell_union_matches_sklearn_on_dense_scan_arcs() -> None:
    """Scan-like input: dense arcs 0.02 m apart, some gaps just under / over eps."""
    rng = np.random.default_rng(5)
    arcs = []
    for _ in range(25):
        c = rng.uniform(-8, 8, 2)
        ang = np.linspace(0, np.pi, int(rng.integers(20, 60))) + rng.uniform(0, 2 * np.pi)
        arcs.append(c + 0.5 * np.column_stack([np.cos(ang), np.sin(ang)]))
    pts = np.concatenate(arcs)
    for eps in (0.5, 1.0, 1.5):
        ref = DBSCAN(eps=eps, min_samples=1).fit_predict(pts)
        cells = _components_cells(pts, eps, np.zeros(pts.shape[0], dtype=np.int64))
        assert cells is not None
        assert same_partition(cells, ref)
        assert same_partition(cluster_points(pts, eps), ref)


def test_grid_search_falls_back_on_huge_extents() -> None:
    pts = np.array([[0.0, 0.0], [0.3, 0.0], [1e15, 1e15], [1e15, 1e15 + 0.2]] * 40)
    pts[:, 0] += np.repeat(np.arange(40) * 3.0, 4)
    assert _components_grid(pts, 0.5, np.zeros(160, dtype=np.int64)) is None
    ref = DBSCAN(eps=0.5, min_samples=1, algorithm="kd_tree").fit_predict(pts)
    assert same_partition(cluster_points(pts, 0.5), ref)
