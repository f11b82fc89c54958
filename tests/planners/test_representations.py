"""Visible-edge pentagons and convex-hull group spaces."""

from __future__ import annotations

import numpy as np
import pytest

from planners.geometry import egg_boundary
from planners.geometry.polygon import signed_distance_static
from planners.grouping import group_labels
from planners.representations import (
    convex_hull_group_space,
    convex_hull_group_spaces,
    group_keypoints,
    pentagons_from_keypoints,
    pentagons_from_members,
    visible_edge_keypoints,
    visible_edge_pentagon,
    visible_edge_pentagons,
)

ROBOT = np.zeros(2)


def _area(poly: np.ndarray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _cross(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))


def _segments_cross(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray) -> bool:
    d1, d2 = _cross(c, d, a), _cross(c, d, b)
    d3, d4 = _cross(a, b, c), _cross(a, b, d)
    return (d1 * d2 < 0) and (d3 * d4 < 0)


def assert_real_pentagon(poly: np.ndarray) -> None:
    """Five distinct vertices, no two non-adjacent edges crossing, positive area."""
    assert poly.shape == (5, 2)
    gaps = np.hypot(*(poly[:, None] - poly[None]).transpose(2, 0, 1))
    assert np.all(gaps[~np.eye(5, dtype=bool)] > 1e-3)
    edges = [(poly[i], poly[(i + 1) % 5]) for i in range(5)]
    for i in range(5):
        for j in range(i + 2, 5):
            if (j + 1) % 5 == i:
                continue
            assert not _segments_cross(*edges[i], *edges[j]), (i, j)
    assert _area(poly) > 0


def _bearing(p: np.ndarray, robot: np.ndarray = ROBOT) -> np.ndarray:
    d = np.asarray(p) - robot
    return np.arctan2(d[..., 1], d[..., 0])


def test_line_across_the_view() -> None:
    members = np.array([[5.0, y] for y in (-2, -1, 0, 1, 2)])
    vel = np.tile([0.0, 1.0], (5, 1))
    assert visible_edge_keypoints(ROBOT, members) == (4, 2, 0)
    pent = visible_edge_pentagon(ROBOT, members, vel)
    assert_real_pentagon(pent)
    p_l, p_c, p_r, p_ro, p_lo = pent
    eggs = egg_boundary(members, vel)
    # p_c: the closest member's boundary point nearest the robot
    k = np.argmin(np.hypot(*eggs[2].T))
    np.testing.assert_allclose(p_c, eggs[2, k])
    # p_l / p_r: the extreme-bearing boundary points of the left / right members
    np.testing.assert_allclose(p_l, eggs[4, np.argmax(_bearing(eggs[4]))])
    np.testing.assert_allclose(p_r, eggs[0, np.argmin(_bearing(eggs[0]))])
    # offsets: 1 m along the unit normal of p_l - p_r, away from the robot
    for base, off in ((p_l, p_lo), (p_r, p_ro)):
        shift = off - base
        assert np.hypot(*shift) == pytest.approx(1.0)
        assert np.dot(shift, p_l - p_r) == pytest.approx(0.0, abs=1e-12)
        assert np.dot(shift, base - ROBOT) > 0
    # for this symmetric-in-x layout the offset is straight along +x
    np.testing.assert_allclose(p_lo - p_l, [1.0, 0.0], atol=0.05)


def test_offset_depth_parameter() -> None:
    members = np.array([[0.0, 4.0], [1.0, 4.5]])
    vel = np.array([[1.0, 0.0], [1.0, 0.0]])
    pent = visible_edge_pentagon(ROBOT, members, vel, offset_m=2.5)
    assert np.hypot(*(pent[4] - pent[0])) == pytest.approx(2.5)
    assert np.hypot(*(pent[3] - pent[2])) == pytest.approx(2.5)
    assert np.hypot(*pent[4]) > np.hypot(*pent[0])


def test_group_straddling_the_pi_bearing() -> None:
    members = np.array([[-5.0, 0.8], [-5.0, -0.8], [-4.5, 0.1]])
    vel = np.tile([0.0, -1.0], (3, 1))
    # seen from the robot looking towards -x, left (counter-clockwise) is -y
    assert visible_edge_keypoints(ROBOT, members) == (1, 2, 0)
    pent = visible_edge_pentagon(ROBOT, members, vel)
    assert_real_pentagon(pent)
    assert pent[0, 1] < -0.8 and pent[2, 1] > 0.8
    assert np.all(pent[3:, 0] < pent[[2, 0], 0])  # offsets further out along -x


def test_rigid_motion_equivariance() -> None:
    rng = np.random.default_rng(5)
    for _ in range(25):
        m = int(rng.integers(1, 6))
        centre = rng.uniform(3, 8) * np.array([1.0, 0.0])
        members = centre + rng.normal(0, 0.7, (m, 2))
        vel = rng.uniform(0.6, 1.5) * np.array([0.3, 1.0]) + rng.normal(0, 0.1, (m, 2))
        base = visible_edge_pentagon(ROBOT, members, vel)
        assert_real_pentagon(base)
        phi = rng.uniform(-np.pi, np.pi)
        rot = np.array([[np.cos(phi), -np.sin(phi)], [np.sin(phi), np.cos(phi)]])
        t = rng.uniform(-10, 10, 2)
        moved = visible_edge_pentagon(ROBOT @ rot.T + t, members @ rot.T + t, vel @ rot.T)
        np.testing.assert_allclose(moved, base @ rot.T + t, atol=1e-9)


def test_one_member_group() -> None:
    member = np.array([[3.0, 1.0]])
    vel = np.array([[0.0, 0.0]])
    assert visible_edge_keypoints(ROBOT, member) == (0, 0, 0)
    pent = visible_edge_pentagon(ROBOT, member, vel)
    assert_real_pentagon(pent)
    egg = egg_boundary(member[0], vel[0])
    b = _bearing(egg)
    np.testing.assert_allclose(pent[0], egg[np.argmax(b)])
    np.testing.assert_allclose(pent[2], egg[np.argmin(b)])
    np.testing.assert_allclose(pent[1], egg[np.argmin(np.hypot(*egg.T))])


def test_group_behind_the_robot_moving_away() -> None:
    # robot at (2, 2) heading +x; the group is behind it (at -x), walking away from it
    robot = np.array([2.0, 2.0])
    members = np.array([[-3.0, 1.5], [-3.5, 2.6], [-4.0, 2.0]])
    vel = np.tile([-1.2, 0.0], (3, 1))
    assert visible_edge_keypoints(robot, members) == (0, 0, 1)
    pent = visible_edge_pentagon(robot, members, vel)
    assert_real_pentagon(pent)
    assert np.all(pent[3:, 0] < pent[[2, 0], 0] - 0.5)


def test_midpoint_rule() -> None:
    edge = np.array([[4.0, 1.0], [4.0, 1.0], [4.0, -1.0]])  # p_c coincides with p_l
    pent = pentagons_from_keypoints(ROBOT, edge, offset_m=1.0)
    np.testing.assert_allclose(pent, [[4, 1], [4, 0], [4, -1], [5, -1], [5, 1]])
    edge = np.array([[4.0, 1.0], [3.5, 0.0], [4.0, -1.0]])
    pent = pentagons_from_keypoints(np.array([10.0, 0.0]), edge, offset_m=1.0)
    np.testing.assert_allclose(pent, [[4, 1], [3.5, 0], [4, -1], [3, -1], [3, 1]])


def test_batched_members_match_single_calls() -> None:
    rng = np.random.default_rng(2)
    key = rng.uniform(-8, 8, (8, 4, 3, 2))  # (K, G, 3, 2)
    vel = rng.normal(0, 1, (8, 4, 3, 2))
    robot = rng.uniform(-1, 1, (8, 1, 2))  # broadcasts over G
    out = pentagons_from_members(robot, key, vel, 1.0, size_const=0.25, egg_offset_m=0.5)
    assert out.shape == (8, 4, 5, 2)
    for k, g in ((0, 0), (3, 2), (7, 3)):
        one = pentagons_from_members(
            robot[k, 0], key[k, g], vel[k, g], 1.0, size_const=0.25, egg_offset_m=0.5
        )
        np.testing.assert_allclose(out[k, g], one)


def test_all_groups_at_once_match_per_group() -> None:
    rng = np.random.default_rng(9)
    pos = rng.uniform(-10, 10, (40, 2))
    vel = rng.normal(0, 1, (40, 2))
    labels = group_labels(pos, vel)
    pents, keys = visible_edge_pentagons(ROBOT, pos, vel, labels, size_const=0.3)
    assert pents.shape == (labels.max() + 1, 5, 2)
    for g in range(labels.max() + 1):
        idx = np.flatnonzero(labels == g)
        local = visible_edge_keypoints(ROBOT, pos[idx])
        np.testing.assert_array_equal(keys[g], idx[list(local)])
        np.testing.assert_allclose(
            pents[g], visible_edge_pentagon(ROBOT, pos[idx], vel[idx], size_const=0.3)
        )
    empty, k = visible_edge_pentagons(ROBOT, np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0))
    assert empty.shape == (0, 5, 2) and k.shape == (0, 3)


def test_group_keypoints_rejects_sparse_labels() -> None:
    with pytest.raises(ValueError, match="every label"):
        group_keypoints(ROBOT, np.zeros((2, 2)), np.array([0, 2]))
    with pytest.raises(ValueError, match="at least one"):
        visible_edge_keypoints(ROBOT, np.zeros((0, 2)))


def test_hull_contains_all_eggs() -> None:
    members = np.array([[2.0, 3.0], [3.0, 3.5], [2.5, 4.5]])
    vel = np.array([[1.0, 0.2], [1.1, 0.0], [0.0, 0.0]])
    hull = convex_hull_group_space(members, vel, 0.35, 0.0)
    eggs = egg_boundary(members, vel).reshape(-1, 2)
    assert np.all(signed_distance_static(eggs, hull[None])[:, 0] <= 1e-9)
    assert _area(hull) > 0
    # every hull vertex is an egg boundary point
    assert np.all(
        np.min(np.hypot(*(hull[:, None] - eggs[None]).transpose(2, 0, 1)), axis=1) < 1e-12
    )
    # LiDAR egg offset shrinks the space
    assert _area(convex_hull_group_space(members, vel, 0.35, 0.5)) < _area(hull)


def test_hull_spaces_padded() -> None:
    pos = np.array([[0.0, 0.0], [1.0, 0.0], [8.0, 8.0]])
    vel = np.array([[1.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    labels = np.array([0, 0, 1])
    out = convex_hull_group_spaces(pos, vel, labels)
    one = convex_hull_group_space(pos[:2], vel[:2])
    assert out.shape[0] == 2
    np.testing.assert_allclose(out[0, : one.shape[0]], one)
    np.testing.assert_allclose(
        out[0, one.shape[0] :], np.repeat(one[-1:], out.shape[1] - one.shape[0], 0)
    )
