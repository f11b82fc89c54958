"""Rasteriser: hand-made images, the round trip polygon -> image -> polygon, IoU."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from matplotlib.path import Path

from planners.geometry.egg import egg_boundary
from planners.geometry.hull import group_hull_spaces
from planners.groupconv.hulls import group_support_hulls, group_support_hulls_numpy, support_hulls
from planners.groupconv.iou import iou
from planners.groupconv.polygons import polygons_from_images, polygons_from_images_qhull
from planners.groupconv.predictor import label_largest_blobs, largest_blobs
from planners.groupconv.raster import Grid, rasterise, rasterise_numpy

SMALL = Grid(8, 0.1)  # pixel centres at -0.35, -0.25, ..., 0.35 m


def _rect(x0: float, x1: float, y0: float, y1: float) -> np.ndarray:
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])


def test_pixels_of_a_rectangle_by_hand():
    # x in [0, 0.3] holds the centres 0.05, 0.15, 0.25 (columns 4, 5, 6); y in [-0.3, -0.1]
    # holds -0.25, -0.15 (rows 1, 2): rows follow +y, columns +x
    img = rasterise(_rect(0.0, 0.3, -0.3, -0.1)[None], np.zeros(2), SMALL)[0]
    expected = np.zeros((8, 8), dtype=bool)
    expected[1:3, 4:7] = True
    np.testing.assert_array_equal(img, expected)
    # the same rectangle moved by the grid centre gives the same image
    moved = rasterise(_rect(5.0, 5.3, 1.7, 1.9)[None], np.array([[5.0, 2.0]]), SMALL)[0]
    np.testing.assert_array_equal(moved, expected)


def test_a_triangle_fills_the_pixels_whose_centre_is_inside():
    tri = np.array([[-0.4, -0.4], [0.42, -0.4], [-0.4, 0.42]])  # below x + y = 0.02
    img = rasterise(tri[None], np.zeros(2), SMALL)[0]
    c = SMALL.offsets_m()
    expected = (c[None, :] + c[:, None]) < 0.02  # [row (y), col (x)]
    np.testing.assert_array_equal(img, expected)


def test_shapes_and_padding():
    polys = np.repeat(_rect(-1, 1, -0.5, 0.5)[None, None], 6, axis=0).repeat(3, axis=1)
    padded = np.concatenate([polys, polys[..., -1:, :]], axis=-2)  # a repeated last vertex
    g = Grid(64, 0.1)
    a = rasterise(polys, np.zeros((6, 1, 2)), g)
    assert a.shape == (6, 3, 64, 64) and a.dtype == bool
    np.testing.assert_array_equal(a, rasterise(padded, np.zeros((6, 1, 2)), g))
    assert a[0, 0].sum() == 20 * 10  # 2 m x 1 m at 0.1 m/px
    out, ok = polygons_from_images(a.reshape(-1, 64, 64), np.zeros((18, 2)), g)
    assert out.ndim == 3 and out.shape[0] == 18 and out.shape[2] == 2 and ok.all()


def test_empty_image_is_flagged():
    img = np.zeros((2, 64, 64), dtype=bool)
    img[1, 30:34, 30:34] = True
    polys, ok = polygons_from_images(img, np.array([[1.0, 2.0], [0.0, 0.0]]), Grid(64, 0.1))
    assert ok.tolist() == [False, True]
    np.testing.assert_allclose(polys[0], np.tile([1.0, 2.0], (polys.shape[1], 1)))
    # the 4 x 4 block spans pixel edges -0.2 .. 0.2 m: its hull is that square
    np.testing.assert_allclose(polys[1].min(axis=0), [-0.2, -0.2], atol=1e-12)
    np.testing.assert_allclose(polys[1].max(axis=0), [0.2, 0.2], atol=1e-12)


def test_iou_by_hand_and_against_matplotlib():
    a = _rect(0, 1, 0, 1)[None]
    b = _rect(0.5, 1.5, 0, 1)[None]
    assert abs(iou(a, b)[0] - 1 / 3) < 0.01  # overlap 0.5, union 1.5
    assert iou(a, a)[0] == 1.0
    assert iou(a, _rect(3, 4, 3, 4)[None])[0] == 0.0
    # a triangle against a square, checked with matplotlib's point-in-polygon on a fine grid
    tri = np.array([[0.0, 0.0], [1.2, 0.1], [0.3, 0.9]])[None]
    xs = np.linspace(-0.1, 1.3, 701)
    pts = np.stack(np.meshgrid(xs, xs), -1).reshape(-1, 2)
    ia, ib = Path(tri[0]).contains_points(pts), Path(a[0]).contains_points(pts)
    assert abs(iou(tri, a)[0] - (ia & ib).sum() / (ia | ib).sum()) < 0.01


def test_largest_blob_is_kept_per_image():
    img = np.zeros((3, 8, 8), dtype=bool)
    img[0, 0, 0] = True
    img[0, 3:5, 2:6] = True  # 8 pixels beat the single one
    img[2, 7, 7] = True
    img[2, 0:2, 0] = True
    img[2, 0, 2] = True  # not 4-connected to the pair
    kept = largest_blobs(img)
    assert kept.sum(axis=(1, 2)).tolist() == [8, 0, 2]
    assert not kept[0, 0, 0] and not kept[2, 7, 7] and kept[2, 1, 0]


@settings(max_examples=150, deadline=None)
@given(
    n=st.integers(1, 4),
    seed=st.integers(0, 2**32 - 1),
    speed=st.floats(0.0, 1.8),
    size_const=st.sampled_from([0.25, 0.35]),
)
def test_round_trip_keeps_iou_above_0_9(n, seed, speed, size_const):
    """A group's hull space (the ``hull`` representation's: convex hull of the members'
    eggs) survives polygon -> 0.08 m image (the model's grid) -> polygon with IoU >= 0.9."""
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-1.2, 1.2, (n, 2))
    heading = rng.uniform(0, 2 * np.pi)
    vel = speed * np.array([np.cos(heading), np.sin(heading)]) + rng.normal(0, 0.1, (n, 2))
    hull = group_hull_spaces([egg_boundary(pos, vel, 20, size_const).reshape(-1, 2)])
    centre = pos.mean(axis=0)[None] + rng.uniform(-0.05, 0.05, (1, 2))  # off the pixel grid
    grid = Grid()
    assert (grid.size_px, grid.res_m) == (80, 0.08)
    back, ok = polygons_from_images(rasterise(hull, centre, grid), centre, grid)
    assert ok.all()
    assert iou(hull, back)[0] >= 0.9


def test_support_hulls_match_qhull():
    rng = np.random.default_rng(4)
    sets, hulls = [], []
    for _ in range(40):
        m = int(rng.integers(1, 5))
        pts = egg_boundary(rng.uniform(-1.5, 1.5, (m, 2)), rng.normal(0, 1, (m, 2))).reshape(-1, 2)
        pts = np.concatenate([pts, np.repeat(pts[:1], 80 - len(pts), axis=0)])  # padded to 80
        sets.append(pts)
        hulls.append(pts)
    fast = support_hulls(np.stack(sets))  # (40, 64, 2)
    exact = group_hull_spaces(hulls)
    assert fast.shape == (40, 64, 2)
    assert iou(fast, exact, res_m=0.01).min() > 0.98
    # every vertex is one of the set's points, and a square's hull is its four corners
    assert all(np.isin(f.view(complex), s.view(complex)).all() for f, s in zip(fast, sets,
                                                                                strict=True))
    square = np.array([[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.5, 0.5]]])
    assert {tuple(v) for v in support_hulls(square)[0]} == {(0, 0), (1, 0), (1, 1), (0, 1)}


# --- the compiled fast paths against their references --------------------------------------


def _blob_images(rng: np.random.Generator, n: int, grid: Grid) -> np.ndarray:
    """Model-like images: rasterised random hulls, some with holes, specks and cut edges."""
    pts = rng.normal(0, rng.uniform(0.1, 1.5, (n, 1, 1)), (n, 12, 2))
    centres = rng.uniform(-2.5, 2.5, (n, 2)) * (rng.random((n, 1)) < 0.3)  # some cut off
    img = rasterise(support_hulls(pts + centres[:, None]), np.zeros((n, 2)), grid)
    noise = rng.random(img.shape) < rng.choice([0.0, 0.002, 0.05], (n, 1, 1))
    return img ^ noise


def _assert_same_hulls(fast: np.ndarray, ref: np.ndarray) -> None:
    """Same polygon: every fast vertex is a reference vertex, and every reference vertex the
    fast one lacks lies on the fast polygon's boundary (a point Qhull kept on an edge)."""
    for f, r in zip(fast, ref, strict=True):
        fv, rv = np.unique(f, axis=0), np.unique(r, axis=0)
        assert np.isin(fv.view(complex), rv.view(complex)).all()
        e0, e1 = f, np.roll(f, -1, axis=0)
        d = e1 - e0
        t = np.clip(np.einsum("vc,pvc->pv", d, rv[:, None] - e0) / np.maximum(
            np.einsum("vc,vc->v", d, d), 1e-300), 0, 1)
        dist = np.linalg.norm(rv[:, None] - (e0 + t[..., None] * d), axis=-1).min(axis=1)
        assert dist.max() < 1e-9
        x, y = f[:, 0], f[:, 1]
        area = 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)
        xr, yr = r[:, 0], r[:, 1]
        area_r = 0.5 * np.sum(xr * np.roll(yr, -1) - np.roll(xr, -1) * yr)
        assert area > 0 and abs(area - area_r) < 1e-9  # counter-clockwise, the same area


def test_fast_polygons_match_qhull_on_random_images():
    rng = np.random.default_rng(7)
    grid = Grid()
    img = _blob_images(rng, 300, grid)
    img[0] = False
    img[1] = True  # the whole grid
    img[2, :, 5] = True  # one column
    img[3, 40, :] = True  # one row
    img[4, 0, 79] = True  # a corner pixel
    centres = rng.normal(0, 3, (300, 2))
    fast, ok = polygons_from_images(img, centres, grid)
    ref, ok_ref = polygons_from_images_qhull(img, centres, grid)
    np.testing.assert_array_equal(ok, ok_ref)
    assert not ok[0] and ok[1:].all()
    np.testing.assert_array_equal(fast[0], np.tile(centres[0], (fast.shape[1], 1)))
    _assert_same_hulls(fast[1:], ref[1:])
    # the whole grid: its four outer corners
    h = grid.half_width_m
    assert {tuple(np.round(v - centres[1], 9)) for v in fast[1]} == {
        (-h, -h), (h, -h), (h, h), (-h, h)}
    # padding: a longer V repeats the last vertex; a shorter one is refused
    longer, _ = polygons_from_images(img[:3], centres[:3], grid, n_vertices=fast.shape[1] + 3)
    np.testing.assert_array_equal(longer[:, -4:], np.repeat(longer[:, -4:-3], 4, axis=1))
    with pytest.raises(ValueError):
        polygons_from_images(img, centres, grid, n_vertices=2)
    assert polygons_from_images(img[:0], centres[:0], grid)[0].shape == (0, 0, 2)


@settings(max_examples=200, deadline=None)
@given(bits=st.lists(st.booleans(), min_size=64, max_size=64))
def test_fast_polygons_match_qhull_on_any_small_image(bits):
    img = np.array(bits).reshape(1, 8, 8)
    fast, ok = polygons_from_images(img, np.array([[0.3, -0.2]]), SMALL)
    ref, ok_ref = polygons_from_images_qhull(img, np.array([[0.3, -0.2]]), SMALL)
    assert ok[0] == ok_ref[0] == img.any()
    if ok[0]:
        _assert_same_hulls(fast, ref)


def test_fast_rasterise_matches_numpy():
    rng = np.random.default_rng(11)
    grid = Grid()
    pts = rng.normal(0, rng.uniform(0.05, 2.0, (200, 1, 1)), (200, 30, 2))
    hulls = support_hulls(pts)  # (200, 64, 2) with repeated vertices
    centres = rng.uniform(-1, 1, (200, 2))
    np.testing.assert_array_equal(rasterise(hulls, centres, grid),
                                  rasterise_numpy(hulls, centres, grid))
    # vertices on pixel centres and rows (the ties of the scanline test), either winding
    lattice = (rng.integers(-5, 5, (100, 5, 2)) + 0.5) * SMALL.res_m
    polys = np.concatenate([support_hulls(lattice), support_hulls(lattice)[:, ::-1]])
    np.testing.assert_array_equal(rasterise(polys, np.zeros(2), SMALL),
                                  rasterise_numpy(polys, np.zeros(2), SMALL))
    # leading axes and broadcasting centres
    a = rasterise(hulls[:12].reshape(3, 4, 64, 2), centres[:3, None], grid)
    assert a.shape == (3, 4, 80, 80)
    np.testing.assert_array_equal(a, rasterise_numpy(hulls[:12].reshape(3, 4, 64, 2),
                                                     centres[:3, None], grid))


def test_fast_largest_blobs_match_scipy():
    rng = np.random.default_rng(3)
    img = _blob_images(rng, 200, Grid())
    np.testing.assert_array_equal(largest_blobs(img), label_largest_blobs(img))
    for density in (0.05, 0.3, 0.5, 0.6, 0.9):  # many blobs, ties of equal size
        img = rng.random((300, 9, 13)) < density
        np.testing.assert_array_equal(largest_blobs(img), label_largest_blobs(img))
    # two blobs of equal size: the one scipy numbers last (first pixel later in row order)
    two = np.zeros((1, 6, 6), dtype=bool)
    two[0, 0, 3:5] = True
    two[0, 4, 0:2] = True
    np.testing.assert_array_equal(largest_blobs(two), label_largest_blobs(two))
    assert largest_blobs(two)[0, 4, 0] and not largest_blobs(two)[0, 0, 3]


@settings(max_examples=200, deadline=None)
@given(bits=st.lists(st.booleans(), min_size=42, max_size=42))
def test_fast_largest_blobs_match_scipy_on_any_small_image(bits):
    img = np.array(bits).reshape(1, 6, 7)
    np.testing.assert_array_equal(largest_blobs(img), label_largest_blobs(img))


def test_fast_group_support_hulls_match_numpy():
    rng = np.random.default_rng(5)
    n, f = 30, 8
    pos = rng.uniform(-3, 3, (n, f, 2))
    eggs = egg_boundary(pos.reshape(-1, 2), rng.normal(0, 1, (n * f, 2))).reshape(n, f, -1, 2)
    members = np.stack([rng.choice(n, 4) for _ in range(12)])  # repeats: ties of one member
    members[0] = 7  # a group of one
    np.testing.assert_array_equal(group_support_hulls(eggs, members),
                                  group_support_hulls_numpy(eggs, members))
    # points on a coarse lattice: many equal projections (ties between points and members)
    lattice = rng.integers(-2, 3, (n, f, 6, 2)).astype(float)
    for d in (4, 8, 64):
        np.testing.assert_array_equal(group_support_hulls(lattice, members, d),
                                      group_support_hulls_numpy(lattice, members, d))
    # one group of every entity: the support hull of the union of their points
    everyone = group_support_hulls(lattice, np.arange(n)[None])
    np.testing.assert_array_equal(everyone[0], support_hulls(lattice.transpose(1, 0, 2, 3)
                                                             .reshape(f, -1, 2)))
