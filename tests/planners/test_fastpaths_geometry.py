"""The compiled pentagon kernel and the nearest-shape kernel's padding skip, against the numpy
functions they stand in for (the pentagons bit for bit)."""

from __future__ import annotations

import numpy as np
import pytest

from planners.geometry.egg import egg_boundary, egg_offsets
from planners.geometry.polygon import (
    _bounds_compiled,
    nearest_signed_distance,
    nearest_signed_distance_numpy,
    signed_distance,
)
from planners.representations import (
    _edge_points,
    _pentagons_compiled,
    _pentagons_kernel,
    edge_points_from_members,
    pentagons_from_keypoints,
    pentagons_from_members,
    visible_edge_pentagons,
)


def _numpy_pentagons(robot, key, vel, offset_m, **egg):
    """The numpy path: edge points, then the midpoint rule and the offsets."""
    return pentagons_from_keypoints(robot, edge_points_from_members(robot, key, vel, **egg),
                                    offset_m)


@pytest.mark.parametrize("seed", range(4))
def test_pentagon_kernel_is_the_numpy_path_bit_for_bit(seed: int) -> None:
    assert _pentagons_compiled is not None  # numba is a dependency
    rng = np.random.default_rng(seed)
    for _ in range(150):
        K, G = int(rng.integers(1, 9)), int(rng.integers(1, 6))
        robot = rng.normal(0, 2, 2)
        key = rng.normal(0, 3, (K, G, 3, 2))
        single = rng.random(G) < 0.4  # one-member groups: the three keys coincide
        key[:, single] = key[:, single, 1:2]
        vel = rng.normal(0, 1.2, (1, G, 3, 2))
        vel[:, rng.random(G) < 0.2] = 0.0  # standing people
        egg = {"size_const": float(rng.choice([0.35, 0.25])),
               "egg_offset_m": float(rng.choice([0.0, 0.5])), "n_points": 20}
        offset_m = float(rng.choice([1.0, 0.4]))
        fast = pentagons_from_members(robot, key, vel, offset_m, **egg)
        np.testing.assert_array_equal(fast, _numpy_pentagons(robot, key, vel, offset_m, **egg))
        assert fast.shape == (K, G, 5, 2)


def test_pentagon_kernel_with_the_robot_inside_an_egg_and_unbatched_shapes() -> None:
    robot = np.array([0.1, 0.0])  # inside the closest member's egg
    key = np.array([[0.5, 1.0], [0.0, 0.0], [0.5, -1.0]])
    vel = np.array([[-1.0, 0.0], [1.0, 0.2], [-1.0, 0.0]])
    fast = pentagons_from_members(robot, key, vel)
    np.testing.assert_array_equal(fast, _numpy_pentagons(robot, key, vel, 1.0))
    assert fast.shape == (5, 2)
    # per-step robots (a batched robot) take the numpy path and agree with the loop
    robots = np.array([[0.1, 0.0], [-3.0, 0.5]])
    both = pentagons_from_members(robots, np.stack([key, key]), vel)
    for i in range(2):
        np.testing.assert_array_equal(both[i], pentagons_from_members(robots[i], key, vel))


def _kernel_vs_numpy(robot: np.ndarray, key: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    got = _pentagons_kernel(robot, key, offsets, 1.0)
    eggs = key[:, :, None, :] + offsets
    ref = pentagons_from_keypoints(robot, _edge_points(robot, key, eggs), 1.0)
    np.testing.assert_array_equal(got, ref)
    return got


def test_pentagon_kernel_degenerate_edges() -> None:
    robot = np.zeros(2)
    # point-sized eggs of one member: p_l = p_c = p_r, no edge: the offset points lie along
    # the direction from the robot to p_c
    one = _kernel_vs_numpy(robot, np.tile([[3.0, 0.0]], (1, 3, 1)), np.zeros((1, 3, 4, 2)))
    np.testing.assert_allclose(one[0], [[3, 0], [3, 0], [3, 0], [4, 0], [4, 0]])
    # the robot on the line p_l p_r (their midpoint): the side of p_c decides
    key = np.array([[[0.0, 2.0], [1.0, 0.0], [0.0, -2.0]]])
    mid = _kernel_vs_numpy(robot, key, np.zeros((1, 3, 4, 2)))
    np.testing.assert_allclose(mid[0], [[0, 2], [1, 0], [0, -2], [1, -2], [1, 2]])
    # p_c on p_l: it becomes the midpoint of p_l and p_r
    key = np.array([[[1.0, 1.0], [1.0, 1.0], [1.0, -1.0]]])
    left = _kernel_vs_numpy(robot, key, np.zeros((1, 3, 4, 2)))
    np.testing.assert_allclose(left[0, 1], [1.0, 0.0])


def test_visible_edge_pentagons_use_the_kernel_and_keep_their_numbers() -> None:
    rng = np.random.default_rng(9)
    pos = rng.uniform(-4, 4, (12, 2))
    vel = rng.normal(0, 1, (12, 2))
    labels = np.array([0, 0, 1, 2, 2, 2, 3, 4, 4, 5, 6, 6])
    pent, keys = visible_edge_pentagons(np.zeros(2), pos, vel, labels)
    np.testing.assert_array_equal(pent, _numpy_pentagons(np.zeros(2), pos[keys], vel[keys], 1.0))


def test_egg_offsets_plus_positions_are_the_boundaries() -> None:
    rng = np.random.default_rng(2)
    pos, vel = rng.normal(size=(6, 2)), rng.normal(size=(6, 2))
    np.testing.assert_array_equal(egg_boundary(pos, vel), pos[:, None, :] + egg_offsets(vel))
    # one velocity for a batch of positions, as the forecast steps of one member
    many = rng.normal(size=(8, 2))
    np.testing.assert_array_equal(egg_boundary(many, vel[0]),
                                  np.stack([egg_boundary(p, vel[0]) for p in many]))


def test_bounds_count_the_vertices_before_the_padding() -> None:
    pent = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [1.0, 2.0], [0.0, 1.0]])
    padded = np.concatenate([pent, np.repeat(pent[-1:], 15, axis=0)])  # to 20 vertices
    point = np.zeros((20, 2))  # a degenerate shape: one vertex
    closed = np.concatenate([pent, pent[:1]])  # last vertex = first, no padding after it
    closed = np.concatenate([closed, np.repeat(closed[-1:], 14, axis=0)])
    egg = egg_boundary(np.array([5.0, 5.0]), np.array([1.0, 0.0]))  # 20 distinct vertices
    polys = np.stack([padded, point, closed, egg])[None]  # (K=1, S=4, V=20, 2)
    _, _, nv = _bounds_compiled(polys)
    assert nv.tolist() == [[5, 1, 6, 20]]
    rng = np.random.default_rng(4)
    pts = rng.uniform(-2, 7, (60, 1, 2))
    full = signed_distance(pts, polys).min(axis=2)
    np.testing.assert_allclose(nearest_signed_distance(pts, polys), full, rtol=0, atol=1e-12)
    np.testing.assert_allclose(nearest_signed_distance_numpy(pts, polys), full, rtol=0,
                               atol=1e-12)


def test_nearest_with_pentagons_and_eggs_padded_together() -> None:
    # the guarded edge-MPC's obstacle set: pentagons padded to the eggs' 20 vertices
    rng = np.random.default_rng(6)
    K, G, E = 8, 4, 7
    pos = rng.uniform(-5, 5, (G, 3, 2))
    pent = np.stack([pentagons_from_members(np.zeros(2), pos + 0.1 * k, rng.normal(size=(G, 3, 2)))
                     for k in range(K)])  # (K, G, 5, 2)
    pent = np.concatenate([pent, np.repeat(pent[:, :, -1:], 15, axis=2)], axis=2)
    eggs = egg_boundary(rng.uniform(-5, 5, (K, E, 2)), rng.normal(size=(E, 2)))  # (K, E, 20, 2)
    shapes = np.concatenate([pent, eggs], axis=1)
    pts = rng.uniform(-6, 6, (109, K, 2))
    full = signed_distance(pts, shapes).min(axis=2)
    np.testing.assert_allclose(nearest_signed_distance(pts, shapes), full, rtol=0, atol=1e-12)
    assert (full < 0).any() and (full > 0).any()


def test_read_only_inputs_compile_no_second_kernel() -> None:
    # a simulator's frames are often read-only views; numba would compile a separate kernel
    # for them (0.2-0.5 s, inside a planner step after the warm-up)
    import planners.geometry.polygon as polygon
    import planners.grouping as grouping
    import planners.representations as representations
    from planners.grouping import group_labels

    rng = np.random.default_rng(1)

    def frozen(a: np.ndarray) -> np.ndarray:
        a = np.array(a)
        a.flags.writeable = False
        return a

    pos, vel = frozen(rng.uniform(0, 6, (9, 2))), frozen(rng.normal(0, 1, (9, 2)))
    labels = group_labels(pos, vel)
    robot = frozen(np.zeros(2))
    pent, keys = visible_edge_pentagons(robot, pos, vel, labels)
    pentagons_from_members(robot, frozen(np.broadcast_to(pos[keys], (8, *keys.shape, 2))),
                           vel[keys])
    shapes = frozen(np.broadcast_to(pent, (8, *pent.shape)))
    nearest_signed_distance(frozen(rng.uniform(-6, 6, (5, 8, 2))), shapes)  # a few shapes
    many = frozen(egg_boundary(rng.uniform(-6, 6, (8, 40, 2)), rng.normal(size=(40, 2))))
    nearest_signed_distance(frozen(rng.uniform(-6, 6, (5, 8, 2))), many)  # the grid search
    kernels = [grouping._nested_dense, representations._pentagons_compiled,
               polygon._nearest_compiled, polygon._nearest_few_compiled, polygon._bounds_compiled]
    for kernel in kernels:
        assert kernel is not None and kernel.signatures
        for signature in kernel.signatures:
            assert not any(getattr(t, "readonly", False) for t in signature), (kernel, signature)


@pytest.mark.parametrize("n_shapes", [1, 3, 12, 32])
def test_few_shapes_scan_is_the_grid_search_bit_for_bit(n_shapes: int) -> None:
    import planners.geometry.polygon as polygon

    assert polygon._nearest_few_compiled is not None and n_shapes <= polygon._FEW_SHAPES
    rng = np.random.default_rng(n_shapes)
    for _ in range(20):
        K = 8
        eggs = egg_boundary(rng.uniform(-5, 5, (K, n_shapes, 2)), rng.normal(size=(n_shapes, 2)))
        pent = np.concatenate([eggs[:, :, ::4], np.repeat(eggs[:, :, -1:], 15, axis=2)], axis=2)
        shapes = np.where(rng.random((1, n_shapes, 1, 1)) < 0.5, eggs, pent)  # both kinds
        pts = rng.uniform(-6, 6, (109, K, 2))
        polys = np.ascontiguousarray(shapes)
        centre, radius, nv = polygon._bounds_compiled(polys)
        few = polygon._nearest_few_compiled(pts, polys, centre, radius, nv)
        grid = polygon._nearest_compiled(pts, polys, centre, radius, nv)
        np.testing.assert_array_equal(few, grid)
        np.testing.assert_allclose(nearest_signed_distance(pts, shapes),
                                   signed_distance(pts, shapes).min(axis=2), rtol=0, atol=1e-12)
