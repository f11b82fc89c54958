"""The composed planner: representations, per-scene parameters, history, closed loop."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from planners.config import PipelineConfig, size_const_for
from planners.errors import ConfigError
from planners.geometry.polygon import signed_distance_static
from planners.history import TrackHistory
from planners.perception import Entities
from planners.pipeline import PipelinePlanner
from planners.registry import get_spec, make_planner
from planners.stages import CATALOGUES, PERCEPTION_STAGES, ModelForecast, PipelineStages
from planners.types import Observation
from tests.factories import lidar_scan


def _obs(pos, vel, *, robot=(0.0, 0.0), goal=(10.0, 0.0), scene="eth", t=0.0, ids=None, scan=None):
    pos = np.asarray(pos, float).reshape(-1, 2)
    vel = np.asarray(vel, float).reshape(-1, 2)
    base = dict(
        t_s=t, dt_s=0.1, robot_pos_m=np.asarray(robot, float), robot_vel_mps=np.zeros(2),
        robot_heading_rad=0.0, goal_m=np.asarray(goal, float), scene=scene,
    )
    if scan is not None:
        return Observation(**base, scan_m=scan[0], scan_vel_mps=scan[1])
    ids = np.arange(pos.shape[0]) if ids is None else np.asarray(ids)
    return Observation(**base, ped_ids=ids, ped_pos_m=pos, ped_vel_mps=vel)


def _stages(representation: str, predictor: str) -> PipelineStages:
    """The paper's stages: ``ped`` eggs are not grouped, hulls and pentagons are."""
    grouping = "none" if representation == "ped" else "nested-dbscan"
    return PipelineStages(
        grouping=CATALOGUES["grouping"][grouping],
        representation=CATALOGUES["representation"][representation],
        predictor=CATALOGUES["predictor"][predictor],
    )


def _planner(representation, predictor, perceptions=("perfect",), **kw):
    p = PipelinePlanner(name="t", perceptions=perceptions,
                        stages=_stages(representation, predictor), config=PipelineConfig(**kw))
    p.reset(scene="eth", goal_m=np.array([10.0, 0.0]), dt_s=0.1)
    return p


PAIR = ([[4.0, 0.5], [4.0, -0.5]], [[0.0, 1.0], [0.0, 1.0]])  # two walking +y side by side


def test_ped_eggs_shapes_and_linear_motion():
    p = _planner("ped", "linear")
    p.act(_obs(*PAIR))
    s = p.last_shapes_
    assert s.shape == (8, 2, 20, 2)
    # each egg moves with its pedestrian: 0.1 m per step along +y
    np.testing.assert_allclose(s[7] - s[0], np.broadcast_to([0.0, 0.7], (2, 20, 2)), atol=1e-12)


def test_nopred_shapes_do_not_move():
    for rep in ("ped", "hull", "edge"):
        p = _planner(rep, "none")
        p.act(_obs(*PAIR))
        s = p.last_shapes_
        np.testing.assert_array_equal(s, np.broadcast_to(s[0], s.shape))


def test_hull_is_one_group_shifted_by_mean_velocity():
    pos = [[4.0, 0.5], [4.0, -0.5]]
    vel = [[0.0, 1.0], [0.0, 1.4]]  # same group (direction equal, speeds within 1 m/s)
    p = _planner("hull", "linear")
    p.act(_obs(pos, vel))
    s = p.last_shapes_
    assert s.shape[1] == 1  # one group
    # rigid shift by the mean velocity (0, 1.2): 0.12 m per step
    np.testing.assert_allclose(s[3] - s[0], np.broadcast_to([0.0, 0.36], s[0].shape), atol=1e-12)
    # both members are inside the hull
    assert (signed_distance_static(np.array(pos), s[0]) < 0).all()


def test_edge_pentagon_per_group():
    groups = PAIR[0] + [[-3.0, 6.0]]
    vel = PAIR[1] + [[1.0, 0.0]]
    pure = _planner("edge-pure", "linear")
    pure.act(_obs(groups, vel))
    s = pure.last_shapes_
    assert s.shape == (8, 2, 5, 2)  # two groups, pentagons
    # the pair's pentagon lies behind its members as seen from the robot (x grows)
    pair = s[0, np.argmin(np.abs(s[0, :, 0, 0] - 4.0))]
    assert pair[:, 0].min() < 4.0 < pair[:, 0].max()
    # guarded (the default): the same pentagons (padded to 20 vertices), then the eggs of the
    # three key members (the pair's two, the walker), moved by their forecasts
    p = _planner("edge", "linear")
    p.act(_obs(groups, vel))
    g = p.last_shapes_
    assert g.shape == (8, 5, 20, 2)
    np.testing.assert_allclose(g[:, :2, :5], s)
    np.testing.assert_allclose(g[:, :2, 5:], np.broadcast_to(s[:, :, -1:], (8, 2, 15, 2)))
    centres = np.array(groups)
    for k in range(8):
        moved = centres + (k + 1) * 0.1 * np.array(vel)
        for shape in g[k, 2:]:
            assert (signed_distance_static(moved, shape[None]) < 0).sum() == 1


def test_lidar_eggs_shrink_by_offset():
    rng = np.random.default_rng(0)
    scan = lidar_scan(np.zeros(2), np.array([[3.0, 0.0]]), np.zeros((1, 2)), rng)
    p = _planner("ped", "none", perceptions=("lidar",))
    p.act(_obs([], [], scan=scan))
    s = p.last_shapes_
    assert s.shape[1] == scan[0].shape[0]
    radius = np.linalg.norm(s[0] - scan[0][:, None, :], axis=-1)
    # standing: front 0.592 - 0.5 = 0.092 m, sides floor at 1e-4 m
    assert radius.max() == pytest.approx(0.5916 - 0.5, abs=1e-3)


def test_univ_uses_smaller_eggs():
    assert size_const_for("univ") == 0.25 and size_const_for("eth") == 0.35
    radii = {}
    for scene in ("eth", "univ"):
        p = PipelinePlanner(name="t", perceptions=("perfect",), stages=_stages("ped", "none"))
        p.reset(scene=scene, goal_m=np.array([10.0, 0.0]), dt_s=0.1)
        p.act(_obs([[3.0, 3.0]], [[0.0, 0.0]], scene=scene))
        radii[scene] = np.linalg.norm(p.last_shapes_[0, 0] - [3.0, 3.0], axis=-1).max()
    # standing still: front radius sqrt(c) / ... = 0.592 (c = 0.35) and 0.5 (c = 0.25)
    assert radii["eth"] == pytest.approx(0.5916, abs=1e-3)
    assert radii["univ"] == pytest.approx(0.5, abs=1e-9)


def test_history_by_id_and_by_matching():
    h = TrackHistory(3, 0.1, 0.5)
    for step in range(3):
        ids = np.array([7, 3]) if step < 2 else np.array([3, 9, 7])
        pos = {3: [0.0, 0.1 * step], 7: [5.0, 0.0], 9: [1.0, 1.0]}
        h.push(np.array([pos[i] for i in ids]), np.zeros((ids.size, 2)), ids)
    w = h.window(np.array([0, 1]))  # current entities: id 3 and id 9
    np.testing.assert_allclose(w[0], [[0.0, 0.0], [0.0, 0.1], [0.0, 0.2]])
    assert np.isnan(w[1, :2]).all() and np.allclose(w[1, 2], [1.0, 1.0])

    m = TrackHistory(3, 0.1, 0.5)
    for step in range(3):  # one point moving +x at 1 m/s, another appearing at the last step
        pts = np.array([[0.1 * step, 0.0]] + ([[3.0, 3.0]] if step == 2 else []))
        m.push(pts, np.array([[1.0, 0.0]] * pts.shape[0]), None)
    w = m.window(np.array([0, 1]))
    np.testing.assert_allclose(w[0], [[0.0, 0.0], [0.1, 0.0], [0.2, 0.0]])
    assert np.isnan(w[1, :2]).all()


def test_sgan_predictor_is_called_with_history():
    seen = []

    class Recorder:
        history_steps = 4

        def predict(self, history_m, *, dt_s, horizon):
            seen.append(history_m.copy())
            return np.repeat(history_m[:, -1:, :], horizon, axis=1)

    stages = replace(_stages("ped", "sgan"), predictor=ModelForecast(lambda ctx: Recorder()))
    p = PipelinePlanner(name="t", perceptions=("perfect",), stages=stages)
    p.reset(scene="eth", goal_m=np.array([10.0, 0.0]), dt_s=0.1)
    for step in range(3):
        p.act(_obs([[4.0, 0.1 * step]], [[0.0, 1.0]], t=0.1 * step))
    last = seen[-1]
    assert last.shape == (1, 4, 2)
    assert np.isnan(last[0, 0]).all()
    np.testing.assert_allclose(last[0, 1:], [[4.0, 0.0], [4.0, 0.1], [4.0, 0.2]])


@pytest.mark.parametrize("name", ["ped-linear", "group-linear"])
def test_closed_loop_avoids_a_standing_group(name):
    planner = make_planner(name)
    goal = np.array([10.0, 0.0])
    planner.reset(scene="eth", goal_m=goal, dt_s=0.1)
    peds = np.array([[5.0, 0.3], [5.0, -0.3]])
    robot = np.zeros(2)
    closest = np.inf
    for step in range(120):
        a = planner.act(_obs(peds, np.zeros((2, 2)), robot=robot, goal=goal, t=0.1 * step)).action
        robot = robot + 0.1 * np.array([a.vx_mps, a.vy_mps])
        closest = min(closest, np.linalg.norm(peds - robot, axis=1).min())
        if np.linalg.norm(goal - robot) < 1.0:
            break
    assert np.linalg.norm(goal - robot) < 1.0
    assert closest > 0.5


def test_edge_linear_closed_loop_with_walkers():
    planner = make_planner("edge-mpc", predictor="linear")
    goal = np.array([10.0, 0.0])
    planner.reset(scene="eth", goal_m=goal, dt_s=0.1)
    pos = np.array([[5.0, -4.0], [5.6, -4.0]])
    vel = np.array([[0.0, 1.0], [0.0, 1.0]])  # a pair crossing the robot's path
    robot = np.zeros(2)
    closest = np.inf
    for step in range(150):
        now = pos + 0.1 * step * vel
        a = planner.act(_obs(now, vel, robot=robot, goal=goal, t=0.1 * step)).action
        robot = robot + 0.1 * np.array([a.vx_mps, a.vy_mps])
        closest = min(closest, np.linalg.norm(pos + 0.1 * (step + 1) * vel - robot, axis=1).min())
        if np.linalg.norm(goal - robot) < 1.0:
            break
    assert np.linalg.norm(goal - robot) < 1.0
    assert closest > 0.5


def test_config_validation():
    known = "edge, edge-pure, hull, ped, ped-boundary"
    with pytest.raises(ConfigError, match=f"representation must be one of {known}"):
        make_planner("edge-mpc", representation="blob")
    with pytest.raises(ConfigError, match="predictor must be one of linear, none, sgan"):
        make_planner("edge-mpc", predictor="oracle")
    with pytest.raises(ConfigError, match="size_const"):
        PipelineConfig(size_const=0.0)
    with pytest.raises(ConfigError, match="no perception stage for sonar"):
        PipelinePlanner(name="t", perceptions=("sonar",), stages=_stages("ped", "none"))


def test_hull_rebuilt_only_for_groups_whose_members_move_apart():
    from planners.geometry.hull import group_hull_spaces
    from planners.layouts import HullLayout

    tri = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    eggs = np.stack([tri, tri + [0.5, 0.0], tri + [9.0, 9.0]])  # stand-ins for eggs
    pos = eggs.mean(axis=1)
    labels = np.array([0, 0, 1])
    hulls = group_hull_spaces([eggs[:2], eggs[2:]])
    layout = HullLayout(pos, eggs, labels, hulls, np.arange(3), np.zeros((3, 2)))
    moves = np.array([[[0.0, 0.0], [0.0, 0.0]], [[2.0, 0.0], [4.0, 0.0]], [[0.0, 1.0], [0.0, 2.0]]])
    shapes = layout.at_steps(pos[:, None, :] + moves)  # K = 2
    # group 1 (one member) is its hull shifted by (0, 2) at step 2
    np.testing.assert_allclose(shapes[1, 1, : hulls.shape[1]], hulls[1] + [0.0, 2.0])
    # group 0 is rebuilt: member 0 stays at x in [0, 1], member 1 moved to x in [4.5, 5.5]
    xs = shapes[1, 0, :, 0]
    assert xs.min() == pytest.approx(0.0) and xs.max() == pytest.approx(5.5)


def test_unicycle_edge_planner_turns_towards_the_goal():
    planner = make_planner("edge-mpc", predictor="linear", kinematics="unicycle", v_max_mps=0.8)
    assert planner.kinematics == "unicycle"
    planner.reset(scene="eth", goal_m=np.array([0.0, 10.0]), dt_s=0.1)
    a = planner.act(_obs(*PAIR, goal=(0.0, 10.0))).action  # heading +x, goal at +y
    assert a.kind == "unicycle"
    assert 0.0 <= a.v_mps <= 0.8 and a.omega_radps > 0.0  # turns left


def test_lidar_keeps_a_long_crowd_cluster():
    """A row of pedestrians shoulder to shoulder chains into one > 3 m scan cluster: kept."""
    row = np.array([[2.0, y] for y in np.arange(-3.0, 3.01, 1.0)])  # 7 people, 1 m apart
    scan = lidar_scan(np.zeros(2), row, np.zeros_like(row), np.random.default_rng(0))
    p = _planner("ped", "none", perceptions=("lidar",))
    p.act(_obs([], [], scan=scan))
    assert p.last_shapes_.shape[1] == scan[0].shape[0]


@pytest.mark.parametrize("goal", [(10.0, 0.0), (10.0, 3.0), (0.0, 10.0)])
def test_edge_mpc_from_inside_a_walkers_egg_moves_away(goal):
    """Robot inside a single walker's egg, the walker closing in: the step increases the gap."""
    walker, walker_vel = np.array([0.6, 0.0]), np.array([-1.0, 0.0])  # front of the egg 0.84 m
    obs = _obs([walker], [walker_vel], goal=goal, ids=[7])
    gaps = {}
    for name in ("edge-mpc", "edge-mpc-pure"):
        p = make_planner(name, predictor="linear")
        p.reset(scene="eth", goal_m=np.array(goal), dt_s=0.1)
        a = p.act(obs).action
        robot_next = np.array([a.vx_mps, a.vy_mps]) * 0.1
        gaps[name] = float(np.linalg.norm(walker + 0.1 * walker_vel - robot_next))
    assert gaps["edge-mpc"] > 0.6
    # the pure method's pentagon lies behind the robot, so it drives on towards the walker
    assert gaps["edge-mpc-pure"] < gaps["edge-mpc"]


def test_reset_warms_up_and_leaves_no_trace():
    """The first reset runs warm-up steps (numba compiled, imports done) that change nothing."""
    walkers = [[2.0, 0.5], [2.0, -0.5], [4.0, 2.0]]
    vel = [[-1.0, 0.0], [-1.0, 0.0], [0.0, -1.0]]
    steps = [_obs(np.array(walkers) + 0.1 * k * np.array(vel), vel, robot=(0.1 * k, 0.0),
                  t=0.1 * k) for k in range(4)]

    def trial(planner):
        planner.reset(scene="eth", goal_m=np.array([10.0, 0.0]), dt_s=0.1)
        return [planner.act(o).action for o in steps]

    p = make_planner("edge-mpc", predictor="linear")
    first = trial(p)  # the warm-up ran in this reset
    assert trial(p) == first  # a second trial (no warm-up) is the same
    from planners import grouping, representations
    from planners.geometry import polygon

    kernels = [polygon._nearest_compiled, polygon._nearest_few_compiled, polygon._bounds_compiled,
               grouping._nested_dense, grouping._cell_union, representations._pentagons_compiled]
    for kernel in kernels:  # compiled (or loaded) before the first real step (Social-GAN's
        # history kernel too, by the predictor's warm-up calls; this planner has none)
        if kernel is not None:
            assert kernel.signatures, kernel


def test_guarded_edge_on_lidar_adds_a_few_eggs_per_group():
    """Dozens of scan points on a person near the robot add at most 3 eggs (+ the keys)."""
    rng = np.random.default_rng(0)
    scan = lidar_scan(np.zeros(2), np.array([[1.0, 0.0]]), np.array([[-0.5, 0.0]]), rng)
    assert scan[0].shape[0] > 20
    p = _planner("edge", "linear", perceptions=("lidar",))
    p.act(_obs([], [], scan=scan))
    n_groups = 1
    assert n_groups + 3 <= p.last_shapes_.shape[1] <= n_groups + 3 + 3


@pytest.mark.parametrize("goal", [(10.0, 0.0), (10.0, 3.0), (0.0, 10.0), (10.0, -2.0)])
def test_lidar_scan_filter_keeps_the_clearance_from_a_closing_walker(goal):
    """A walker 0.8 m ahead (0.3 m beyond the scan points on its near side) closing at 1 m/s:
    on scan points, with ``edge_lidar_filter`` the step keeps the 0.6 m clearance from its
    centre, without it (the paper's eggs on scan points, 0.09 m deep) it steps to the collision
    distance; edge-mpc's LiDAR default (the people in the scan, their full eggs and the
    first-step filter at their centres) keeps the clearance."""
    person, vel = np.array([0.8, 0.0]), np.array([-1.0, 0.0])
    scan = lidar_scan(np.zeros(2), person[None], vel[None], np.random.default_rng(0))
    points = replace(get_spec("edge-mpc").pipeline, perception=PERCEPTION_STAGES)
    gaps = {}
    for name, stages, kw in (("points", points, {}),
                             ("filter", points, {"edge_lidar_filter": True}),
                             ("people", get_spec("edge-mpc").pipeline, {})):
        p = PipelinePlanner(name="t", perceptions=("lidar",),
                            stages=stages.with_named(predictor="linear"),
                            config=PipelineConfig(**kw))
        p.reset(scene="eth", goal_m=np.array(goal), dt_s=0.1)
        a = p.act(_obs([], [], scan=scan, goal=goal)).action
        robot_next = np.array([a.vx_mps, a.vy_mps]) * 0.1
        gaps[name] = float(np.linalg.norm(person + 0.1 * vel - robot_next))
    assert gaps["filter"] >= 0.6
    assert gaps["people"] >= 0.6
    assert gaps["points"] < 0.6


def test_scan_points_filtered_at_the_centre_behind_them():
    """people_at_steps moves each guarded scan point 0.5 m (the egg offset) along its ray."""
    scan = (np.array([[2.0, 0.0], [0.0, -1.0]]), np.zeros((2, 2)))
    for flag, expect in ((False, None), (True, [[2.5, 0.0], [0.0, -1.5]])):
        p = _planner("edge", "none", perceptions=("lidar",), edge_lidar_filter=flag)
        rep = p._modes["lidar"].representation
        layout = rep.build(Entities(scan[0], scan[1], True), np.array([0, 1]), np.zeros(2))
        future = np.repeat(scan[0][layout.tracked][:, None], 8, axis=1)
        people = layout.people_at_steps(future)
        if expect is None:
            assert people is None
        else:
            got = people[0][np.lexsort(people[0].T[::-1])]
            want = np.array(expect)[np.lexsort(np.array(expect).T[::-1])]
            np.testing.assert_allclose(got, want, atol=1e-12)


def test_lidar_guard_offset_sets_the_guard_eggs_only_with_lidar():
    scan = np.array([[2.0, 0.0]])
    for perception, offset, radius in (("lidar", None, 0.0916), ("lidar", 0.0, 0.5916),
                                       ("perfect", 0.3, 0.5916)):
        p = _planner("edge", "none", perceptions=(perception,), edge_guard_lidar_offset_m=offset)
        rep = p._modes[perception].representation
        layout = rep.build(Entities(scan, np.zeros((1, 2)), perception == "lidar"),
                           np.array([0]), np.zeros(2))
        r = np.hypot(*(layout.guard_eggs_m[0] - scan[0]).T)
        assert r.max() == pytest.approx(radius, abs=1e-3), (perception, offset)
