"""Convex hulls of point sets and polygon padding."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from planners.geometry import convex_hull_space, group_hull_spaces, pad_polygons
from planners.geometry.polygon import signed_distance_static


def _area(poly: np.ndarray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def test_square_with_interior_points() -> None:
    pts = np.array([[0, 0], [2, 0], [2, 2], [0, 2], [1, 1], [0.5, 1.5], [1, 0]], float)
    hull = convex_hull_space(pts)
    assert hull.shape == (4, 2)
    assert _area(hull) == pytest.approx(4.0)  # positive: counter-clockwise
    assert {tuple(p) for p in hull} == {(0, 0), (2, 0), (2, 2), (0, 2)}


def test_random_points_contained_and_ccw() -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        pts = rng.normal(size=(int(rng.integers(3, 40)), 2))
        hull = convex_hull_space(pts)
        assert _area(hull) == pytest.approx(ConvexHull(pts).volume)
        d = signed_distance_static(pts, hull[None])[:, 0]
        assert np.all(d <= 1e-9)


def test_one_point_and_duplicates() -> None:
    hull = convex_hull_space(np.array([[1.0, 2.0]]))
    np.testing.assert_array_equal(hull, [[1, 2]] * 3)
    hull = convex_hull_space(np.array([[1.0, 2.0]] * 5))
    np.testing.assert_array_equal(hull, [[1, 2]] * 3)
    d = signed_distance_static(np.array([[4.0, 6.0]]), hull[None])
    assert d[0, 0] == pytest.approx(5.0)


def test_two_and_collinear_points_give_a_segment() -> None:
    hull = convex_hull_space(np.array([[0.0, 0.0], [3.0, 4.0]]))
    assert hull.shape == (3, 2)
    assert {tuple(p) for p in hull} == {(0, 0), (3, 4)}
    line = np.array([[0, 0], [1, 1], [2, 2], [-1, -1], [0.5, 0.5]], float)
    hull = convex_hull_space(line)
    assert {tuple(p) for p in hull} == {(-1, -1), (2, 2)}
    # distance to the degenerate polygon is the distance to the segment
    d = signed_distance_static(np.array([[1.0, -1.0], [4.0, 2.0]]), hull[None])[:, 0]
    np.testing.assert_allclose(d, [np.sqrt(2), 2.0])


def test_bad_input() -> None:
    with pytest.raises(ValueError, match="shape"):
        convex_hull_space(np.zeros((0, 2)))
    with pytest.raises(ValueError, match="finite"):
        convex_hull_space(np.array([[0, 0], [np.nan, 1], [1, 0]]))


def test_pad_polygons_repeats_last_vertex_and_keeps_distances() -> None:
    tri = np.array([[0, 0], [1, 0], [0, 1]], float)
    sq = np.array([[0, 0], [2, 0], [2, 2], [0, 2], [-1, 1]], float)
    padded = pad_polygons([tri, sq])
    assert padded.shape == (2, 5, 2)
    np.testing.assert_array_equal(padded[0, 3:], [[0, 1], [0, 1]])
    np.testing.assert_array_equal(padded[1], sq)
    pts = np.array([[0.2, 0.2], [3.0, 3.0], [-2.0, 0.5]])
    np.testing.assert_allclose(
        signed_distance_static(pts, padded[:1]), signed_distance_static(pts, tri[None])
    )
    assert pad_polygons([tri], n_vertices=7).shape == (1, 7, 2)
    assert pad_polygons([]).shape == (0, 0, 2)
    with pytest.raises(ValueError, match="shorter"):
        pad_polygons([sq], n_vertices=3)


def test_group_hull_spaces() -> None:
    sets = [np.array([[0, 0], [1, 0], [0, 1], [0.2, 0.2]]), np.array([[5.0, 5.0]])]
    out = group_hull_spaces(sets)
    assert out.shape == (2, 3, 2)
    np.testing.assert_array_equal(out[1], [[5, 5]] * 3)
    assert _area(out[0]) == pytest.approx(0.5)


def test_nearly_collinear_points_stay_valid() -> None:
    t = np.linspace(0, 1, 10)
    pts = np.stack([t, 2 * t + 1e-13 * np.sin(7 * t)], axis=1)
    hull = convex_hull_space(pts)
    assert hull.shape[0] >= 3 and np.all(np.isfinite(hull))
    d = signed_distance_static(np.array([[0.5, 1.0], [2.0, 4.0]]), hull[None])[:, 0]
    np.testing.assert_allclose(d, [0.0, np.sqrt(5.0)], atol=1e-9)
