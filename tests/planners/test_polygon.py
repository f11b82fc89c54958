"""Signed distance and inside tests against hand-computed squares and triangles."""

from __future__ import annotations

import numpy as np
import pytest

from planners.geometry.polygon import (
    nearest_signed_distance,
    nearest_signed_distance_numpy,
    point_in_polygon,
    signed_distance,
    signed_distance_static,
)

SQUARE = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]])  # side 2, centre (1, 1)
TRIANGLE = np.array([[0.0, 0.0], [4.0, 0.0], [0.0, 3.0]])  # right triangle, hypotenuse 5


@pytest.mark.parametrize(
    ("point", "expected"),
    [
        ((1.0, 1.0), -1.0),  # centre: 1 m to every side
        ((1.5, 1.0), -0.5),  # nearer the right side
        ((3.0, 1.0), 1.0),  # right of the square
        ((3.0, 3.0), np.sqrt(2.0)),  # beyond the corner (2, 2)
        ((-1.0, -1.0), np.sqrt(2.0)),
        ((2.0, 1.0), 0.0),  # on an edge
        ((1.0, -0.25), 0.25),
    ],
)
def test_square(point, expected):
    d = signed_distance_static(np.array([point]), SQUARE[None])
    assert d.shape == (1, 1)
    assert d[0, 0] == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize(
    ("point", "expected"),
    [
        # inside at (1, 1): legs at distance 1; hypotenuse 3x + 4y = 12 at |3+4-12|/5 = 1
        ((1.0, 1.0), -1.0),
        # inside at (0.5, 0.5): legs 0.5, hypotenuse |1.5+2-12|/5 = 1.7 -> 0.5
        ((0.5, 0.5), -0.5),
        # outside beyond the hypotenuse at (4, 3): |12+12-12|/5 = 2.4, foot (2.56, 1.08) on edge
        ((4.0, 3.0), 2.4),
        ((5.0, 0.0), 1.0),  # beyond the vertex (4, 0)
        ((-3.0, -4.0), 5.0),  # beyond the vertex (0, 0)
    ],
)
def test_triangle(point, expected):
    d = signed_distance_static(np.array([point]), TRIANGLE[None])
    assert d[0, 0] == pytest.approx(expected, abs=1e-12)


def test_winding_order_does_not_matter():
    pts = np.random.default_rng(0).uniform(-1, 3, size=(200, 2))
    a = signed_distance_static(pts, SQUARE[None])
    b = signed_distance_static(pts, SQUARE[::-1][None])
    np.testing.assert_allclose(a, b)


def test_padded_polygon_equals_unpadded():
    pts = np.random.default_rng(1).uniform(-2, 5, size=(300, 2))
    padded = np.concatenate([TRIANGLE, np.repeat(TRIANGLE[-1:], 5, axis=0)])
    np.testing.assert_allclose(
        signed_distance_static(pts, padded[None]), signed_distance_static(pts, TRIANGLE[None])
    )
    np.testing.assert_array_equal(point_in_polygon(pts, padded), point_in_polygon(pts, TRIANGLE))


def test_sign_matches_inside_test_and_nonconvex():
    # an L-shaped (non-convex) polygon: the notch at (1.5, 1.5) is outside
    ell = np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]], dtype=float)
    assert not point_in_polygon(np.array([1.5, 1.5]), ell)
    assert point_in_polygon(np.array([0.5, 1.5]), ell)
    pts = np.random.default_rng(2).uniform(-0.5, 2.5, size=(500, 2))
    d = signed_distance_static(pts, ell[None])[:, 0]
    inside = point_in_polygon(pts, ell)
    assert np.all((d < 0) == inside)


def test_batched_steps_and_shapes():
    # step 0: square at the origin and triangle; step 1: both shifted by (10, 0)
    shift = np.array([10.0, 0.0])
    tri_padded = np.concatenate([TRIANGLE, TRIANGLE[-1:]])
    step0 = np.stack([SQUARE, tri_padded])
    polys = np.stack([step0, step0 + shift])  # (K=2, S=2, V=4, 2)
    pts = np.array([[[1.0, 1.0], [11.0, 1.0]], [[3.0, 1.0], [3.0, 1.0]]])  # (R=2, K=2, 2)
    d = signed_distance(pts, polys)
    assert d.shape == (2, 2, 2)
    # rollout 0 sits at (1,1) relative to the shapes at both steps
    np.testing.assert_allclose(d[0, 0], [-1.0, -1.0])
    np.testing.assert_allclose(d[0, 1], [-1.0, -1.0])
    # rollout 1 at (3, 1), step 0: 1 m right of the square; beyond the hypotenuse
    # 3x + 4y = 12 by |9 + 4 - 12| / 5 = 0.2 (foot (2.88, 0.84) lies on the edge)
    np.testing.assert_allclose(d[1, 0], [1.0, 0.2])
    # step 1: 7 m left of the shifted square (x from 10 to 12) and of the shifted triangle's
    # vertical leg x = 10, y in [0, 3]
    np.testing.assert_allclose(d[1, 1], [7.0, 7.0])


def test_no_shapes():
    d = signed_distance(np.zeros((3, 8, 2)), np.zeros((8, 0, 5, 2)))
    assert d.shape == (3, 8, 0)


def test_shape_mismatch_raises():
    with pytest.raises(ValueError, match="K=8"):
        signed_distance(np.zeros((3, 8, 2)), np.zeros((7, 1, 5, 2)))


@pytest.mark.parametrize(("seed", "S"), [(3, 12), (4, 150), (5, 1)])
def test_nearest_equals_min_of_full(seed, S):
    rng = np.random.default_rng(seed)
    K = 4
    # random star-shaped polygons of 7 vertices, padded to 9, scattered over 10 m
    ang = np.sort(rng.uniform(0, 2 * np.pi, size=(K, S, 7)), axis=-1)
    rad = rng.uniform(0.3, 1.5, size=(K, S, 7))
    centre = rng.uniform(-5, 5, size=(K, S, 1, 2))
    polys = centre + np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=-1)
    polys = np.concatenate([polys, np.repeat(polys[:, :, -1:], 2, axis=2)], axis=2)
    pts = rng.uniform(-6, 6, size=(50, K, 2))
    full = signed_distance(pts, polys)
    np.testing.assert_allclose(nearest_signed_distance(pts, polys), full.min(axis=2))
    np.testing.assert_allclose(nearest_signed_distance_numpy(pts, polys), full.min(axis=2))
    assert S == 1 or (full < 0).any()  # some points are inside a shape


def test_nearest_no_shapes_is_inf():
    for f in (nearest_signed_distance, nearest_signed_distance_numpy):
        assert np.isinf(f(np.zeros((2, 3, 2)), np.zeros((3, 0, 4, 2)))).all()


def test_nearest_padded_and_on_squares():
    # two squares; points inside the first, between them, inside the second
    sq2 = SQUARE + [5.0, 0.0]
    tri_padded = np.concatenate([TRIANGLE + [0.0, 10.0], np.repeat(TRIANGLE[-1:] + [0, 10], 1, 0)])
    polys = np.stack([SQUARE, sq2, tri_padded])[None]  # (K=1, S=3, V=4, 2)
    pts = np.array([[[1.0, 1.0]], [[3.5, 1.0]], [[6.5, 1.0]]])  # (R=3, K=1, 2)
    for f in (nearest_signed_distance, nearest_signed_distance_numpy):
        np.testing.assert_allclose(f(pts, polys)[:, 0], [-1.0, 1.5, -0.5])


def test_nearest_far_points_and_one_tiny_shape():
    # a single tiny shape far from the points (the grid must stay small and exact)
    tiny = (TRIANGLE * 1e-3 + [50.0, -20.0])[None, None]  # (K=1, S=1, 3, 2)
    pts = np.array([[[0.0, 0.0]], [[100.0, 0.0]]])
    expected = signed_distance(pts, tiny).min(axis=2)
    np.testing.assert_allclose(nearest_signed_distance(pts, tiny), expected)
