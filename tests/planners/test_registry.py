"""Contract tests over every registered planner (Gymnasium-style registry checks)."""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pytest

from planners.errors import CrowdNavError, PerceptionMismatchError, UnknownPlannerError
from planners.registry import PLANNERS, get_spec, make_planner, register, unregister
from planners.types import STAGES, HolonomicAction, Observation, Planner, UnicycleAction
from tests.factories import lidar_scan

CASES = [(name, p) for name, spec in sorted(PLANNERS.items()) for p in spec.perceptions]

PAPER_METHODS = {
    # Table I (perfect) and Table II (LiDAR) of the paper, MPC methods
    "ped-nopred": {"perfect"},
    "ped-linear": {"perfect"},
    "ped-sgan": {"perfect"},
    "group-nopred": {"perfect", "lidar"},
    "group-linear": {"perfect", "lidar"},
    "group-sgan": {"perfect"},
    "edge-mpc": {"perfect", "lidar"},
    "lidar-nopred": {"lidar"},
    "lidar-linear": {"lidar"},
}


def _crowd(step: int):
    """Six pedestrians: a pair walking -x ahead of the robot, a trio crossing, one standing."""
    pos0 = np.array([[4.0, 0.4], [4.0, -0.6], [2.0, 3.0], [2.8, 3.2], [2.4, 3.8], [6.0, -3.0]])
    vel = np.array([[-1.0, 0.0], [-1.0, 0.0], [0.0, -1.2], [0.0, -1.2], [0.0, -1.2], [0.0, 0.0]])
    return np.arange(10, 16), pos0 + 0.1 * step * vel, vel


def observation(step: int, perception: str, rng: np.random.Generator | None = None) -> Observation:
    ids, pos, vel = _crowd(step)
    base = dict(
        t_s=0.1 * step,
        dt_s=0.1,
        robot_pos_m=np.zeros(2),
        robot_vel_mps=np.zeros(2),
        robot_heading_rad=0.0,
        goal_m=np.array([10.0, 0.0]),
        scene="eth",
    )
    if perception == "perfect":
        return Observation(**base, ped_ids=ids, ped_pos_m=pos, ped_vel_mps=vel)
    scan, scan_vel = lidar_scan(np.zeros(2), pos, vel, rng or np.random.default_rng(step))
    return Observation(**base, scan_m=scan, scan_vel_mps=scan_vel)


def _ready(name: str) -> Planner:
    """A fresh planner reset for an ETH trial.

    The Social-GAN planners load the official checkpoint when ``../shared`` has it, else the
    committed ``planners/checkpoints/predictor_eth.pt``; both are always available to this
    suite, so a failing ``reset`` is a failure, never a skip.
    """
    planner = make_planner(name)
    planner.reset(scene="eth", goal_m=np.array([10.0, 0.0]), dt_s=0.1)
    return planner


def test_every_paper_method_is_registered_where_the_paper_runs_it():
    for name, perceptions in PAPER_METHODS.items():
        assert set(PLANNERS[name].perceptions) == perceptions, name
    assert "straight" in PLANNERS


@pytest.mark.parametrize(("name", "perception"), CASES)
def test_contract(name, perception):
    planner = _ready(name)
    assert isinstance(planner, Planner)
    assert planner.name == name
    v_max = float(get_spec(name).config.get("v_max_mps", 1.75))
    for step in range(3):
        obs = observation(step, perception)
        t0 = time.perf_counter()
        result = planner.act(obs)
        wall_s = time.perf_counter() - t0
        a = result.action
        assert a.kind == planner.kinematics
        if isinstance(a, HolonomicAction):
            assert np.isfinite([a.vx_mps, a.vy_mps]).all()
            assert np.hypot(a.vx_mps, a.vy_mps) <= v_max + 1e-9
        else:
            assert isinstance(a, UnicycleAction)
            assert np.isfinite([a.v_mps, a.omega_radps]).all()
            assert abs(a.v_mps) <= v_max + 1e-9
        assert set(result.timings_s) <= set(STAGES)
        # each stage is timed inside act(): none is negative and together they fit in its wall
        # time (a stage counted twice, or a stale clock, would break this)
        assert min(result.timings_s.values()) >= 0.0
        assert result.total_s <= wall_s
        if name != "straight":
            assert set(result.timings_s) == set(STAGES)


@pytest.mark.parametrize(("name", "perception"), CASES)
def test_same_input_same_output(name, perception):
    actions = []
    for _ in range(2):
        planner = _ready(name)
        actions.append([
            r.action
            for r in (planner.act(observation(s, perception)) for s in range(3))
        ])
    assert actions[0] == actions[1]


@pytest.mark.parametrize(
    ("name", "wrong"), [("ped-linear", "lidar"), ("lidar-linear", "perfect")]
)
def test_perception_mismatch_is_a_clear_error(name, wrong):
    planner = _ready(name)
    with pytest.raises(PerceptionMismatchError, match=f"got a {wrong} observation"):
        planner.act(observation(0, wrong))


def test_unknown_name_lists_the_known_ones():
    with pytest.raises(UnknownPlannerError) as info:
        make_planner("nope")
    for name in ("edge-mpc", "group-linear", "straight"):
        assert name in str(info.value)


def test_register_then_unregister_a_lab_planner():
    spec = dataclasses.replace(get_spec("straight"), name="lab-straight")
    assert "lab-straight" not in PLANNERS
    register(spec)
    try:
        assert make_planner("lab-straight").name == "lab-straight"
    finally:
        assert unregister("lab-straight") is spec
    assert "lab-straight" not in PLANNERS
    with pytest.raises(UnknownPlannerError):
        unregister("lab-straight")


def test_overrides_and_describe():
    planner = make_planner("edge-mpc", predictor="linear", v_max_mps=1.2)
    assert planner.stages.predictor.name == "linear"
    assert planner.stages.representation.name == "edge"  # the other stages stay
    assert planner.config.v_max_mps == 1.2
    d = get_spec("edge-mpc").describe()
    assert d == {
        "name": "edge-mpc", "perception": "pedestrians+scan-people", "grouping": "nested-dbscan",
        "representation": "edge", "predictor": "sgan", "controller": "sampling-mpc",
        "kinematics": "holonomic", "v_max_mps": 1.75, "horizon": 8,
    }
    assert get_spec("edge-mpc").with_overrides(predictor="linear").describe()["predictor"] == (
        "linear")
    assert get_spec("ped-linear").describe()["grouping"] == "none"


def test_act_before_reset_raises():
    with pytest.raises(CrowdNavError, match="reset"):
        make_planner("group-linear").act(observation(0, "perfect"))


@pytest.mark.parametrize(("name", "perception"), CASES)
def test_empty_scene_heads_for_the_goal(name, perception):
    planner = _ready(name)
    obs = observation(0, perception)
    if perception == "perfect":
        empty = dict(ped_ids=np.zeros(0, np.int64), ped_pos_m=np.zeros((0, 2)),
                     ped_vel_mps=np.zeros((0, 2)))
    else:
        empty = dict(scan_m=np.zeros((0, 2)), scan_vel_mps=np.zeros((0, 2)))
    for _ in range(3):  # a recurrent policy (crowdattn-rl) starts slowly from rest
        a = planner.act(dataclasses.replace(obs, **empty)).action
    assert a.vx_mps > 1.0  # the goal is at +x


def test_a_new_predictor_registers_by_its_factory(monkeypatch):
    """A planner made of a new predictor factory: no registry or pipeline code changes."""
    from planners import registry
    from planners.stages import ConvexHulls, ModelForecast, NestedDbscan, PipelineStages

    class Stay:  # a trajectory model that says everyone stays
        history_steps = 2

        def predict(self, history_m, *, dt_s, horizon):
            return np.repeat(history_m[:, -1:, :], horizon, axis=1)

    model = ModelForecast(lambda ctx: Stay(), "stay")
    stages = PipelineStages(NestedDbscan(), ConvexHulls(), model)
    spec = registry.pipeline_spec("toy-mpc", ("perfect",), stages)
    monkeypatch.setitem(registry._REGISTRY, "toy-mpc", spec)
    assert get_spec("toy-mpc").describe()["predictor"] == "stay"
    toy, nopred = make_planner("toy-mpc"), make_planner("group-nopred")
    for planner in (toy, nopred):
        planner.reset(scene="eth", goal_m=np.array([10.0, 0.0]), dt_s=0.1)
    for step in range(3):  # a model that keeps everyone still plans as no prediction does
        obs = observation(step, "perfect")
        assert toy.act(obs).action == nopred.act(obs).action
        np.testing.assert_allclose(toy.last_shapes_, nopred.last_shapes_)
