"""The pedestrian rule's hit test (planners.mpc.EggCentres): the paper's code asks only the
nearest pedestrian's analytic egg; ``hit_test="any-polygon"`` keeps our earlier test (any of the
20-point egg polygons). Hand-made states."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planners.geometry.egg import personal_space
from planners.layouts import EggRepresentation, EggSpec
from planners.mpc import EggCentres, MpcConfig, nearest_egg_hits, proximity_distances, rollout_costs
from planners.perception import Entities

SPEC = EggSpec(n_points=20, size_const=0.35, offset_m=0.0)


def _one_step(points: list[tuple[float, float]]) -> np.ndarray:
    """(R, 1, 2) rollouts of one point each."""
    return np.asarray(points, float)[:, None, :]


def _layout(pos: list[tuple[float, float]], vel: list[tuple[float, float]], hit_test: str):
    rep = EggRepresentation(SPEC, hit_test=hit_test)  # type: ignore[arg-type]
    ents = Entities(np.asarray(pos, float), np.asarray(vel, float), is_scan=False)
    layout = rep.build(ents, np.arange(len(pos)), np.zeros(2))
    future = np.asarray(pos, float)[:, None, :]  # (n, K=1, 2): no prediction
    return layout.at_steps(future), layout.centres_at_steps(future)


def test_analytic_egg_between_two_polygon_vertices():
    """A walker at 1.3 m/s along +x: at 9 deg (half way between the polygon's vertices at 0 and
    18 deg) the analytic radius is 0.948 m, the polygon's edge 0.931 m. A point at 0.94 m is
    inside the paper's egg and outside our polygon."""
    r9 = float(personal_space(math.radians(9.0), 1.3))
    assert r9 == pytest.approx(0.94816, abs=1e-5)
    p = 0.94 * np.array([math.cos(math.radians(9.0)), math.sin(math.radians(9.0))])
    shapes, centres = _layout([(0.0, 0.0)], [(1.3, 0.0)], "nearest-egg")
    assert isinstance(centres, EggCentres)
    d, hit = proximity_distances(_one_step([tuple(p)]), shapes, centres)
    assert bool(hit[0, 0]) and d[0, 0] == pytest.approx(-0.94)
    shapes, plain = _layout([(0.0, 0.0)], [(1.3, 0.0)], "any-polygon")
    assert isinstance(plain, np.ndarray)
    d, hit = proximity_distances(_one_step([tuple(p)]), shapes, plain)
    assert not hit[0, 0] and d[0, 0] == pytest.approx(0.94)
    # on the boundary counts as inside (the paper's ``dist <= boundary``)
    dc, inside = nearest_egg_hits(_one_step([(0.9539392014169457, 0.0)]),
                                  EggCentres(np.zeros((1, 1, 2)), np.array([[1.3, 0.0]])))
    assert bool(inside[0, 0]) and dc[0, 0] == pytest.approx(0.9539392014169457)


def test_only_the_nearest_pedestrians_egg_is_asked():
    """A stands at the origin (0.5 m behind it); B walks +x at 1.3 m/s from (-1.45, 0), its
    front egg reaching x = -0.496. The point (-0.6, 0) is 0.6 m from A (nearest, outside A's
    egg) and 0.85 m in front of B (inside B's egg): no hit for the paper's test, a hit for
    ours."""
    pos, vel = [(0.0, 0.0), (-1.45, 0.0)], [(0.0, 0.0), (1.3, 0.0)]
    pts = _one_step([(-0.6, 0.0)])
    shapes, centres = _layout(pos, vel, "nearest-egg")
    d, hit = proximity_distances(pts, shapes, centres)
    assert not hit[0, 0] and d[0, 0] == pytest.approx(0.6)
    shapes, plain = _layout(pos, vel, "any-polygon")
    d, hit = proximity_distances(pts, shapes, plain)
    assert bool(hit[0, 0]) and d[0, 0] == pytest.approx(-0.6)


def test_cost_with_the_nearest_egg_rule_by_hand():
    """One straight rollout x = 0.5 .. 4.0 past a standing person at (1.5, 0.2) (egg: 0.592 m
    in front along +x, 0.5 m elsewhere): x = 1.0 is 0.54 m away (outside), x = 1.5 0.2 m
    (inside): from the third point on the centre distance is negated."""
    cfg = MpcConfig()
    pts = np.array([[[0.5 * k, 0.0] for k in range(1, 9)]])
    centre = np.array([1.5, 0.2])
    centres = EggCentres(np.broadcast_to(centre, (8, 1, 2)), np.zeros((1, 2)))
    dc = [math.hypot(0.5 * k - 1.5, 0.2) for k in range(1, 9)]
    assert dc[1] > 0.5 and dc[2] < 0.5
    d = [dc[0], dc[1]] + [-x for x in dc[2:]]
    goal = np.array([6.0, 3.0])
    expected = 0.65 * sum(0.9**i * math.exp(-d[i]) for i in range(8)) + 0.35 * math.hypot(5.0, 3.0)
    shapes = np.zeros((8, 1, 20, 2))  # not read by the nearest-egg test
    c = rollout_costs(pts, shapes, goal, cfg, start_m=np.zeros(2), centres_m=centres)
    assert c[0] == pytest.approx(expected, rel=1e-12)


def test_no_pedestrians_and_bad_option():
    d, hit = proximity_distances(_one_step([(1.0, 1.0)]), np.zeros((1, 0, 20, 2)),
                                 EggCentres(np.zeros((1, 0, 2)), np.zeros((0, 2))))
    assert np.isinf(d).all() and not hit.any()
    with pytest.raises(ValueError, match="hit_test"):
        EggRepresentation(SPEC, hit_test="every-egg")  # type: ignore[arg-type]
