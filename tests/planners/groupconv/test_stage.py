"""group-conv in the planner: committed checkpoints, one planning step, fallbacks, errors."""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pytest
import torch

from planners.errors import DataFileError
from planners.groupconv.hulls import group_support_hulls
from planners.groupconv.iou import iou
from planners.groupconv.model import GroupConvNet
from planners.groupconv.predictor import (
    GroupConvPredictor,
    cached_net,
    checkpoint_path,
    load_checkpoint,
)
from planners.groupconv.stage import (
    ConvHullRepresentation,
    ConvHulls,
    MemberPasts,
    MemberPastsStage,
    flow_pasts,
)
from planners.groupconv.train import evaluate_iou
from planners.layouts import EggSpec
from planners.perception import Entities
from planners.pipeline import PipelinePlanner
from planners.predictors import shift_shapes
from planners.registry import get_spec, make_planner
from planners.stages import NestedDbscan, PipelineStages
from planners.types import HolonomicAction, Observation
from tests.factories import lidar_scan
from tests.timing import load_factor, scaled_s

from .walkers import walking_groups

SCENES = ("eth", "hotel", "univ", "zara1", "zara2")
EGG = EggSpec(20, 0.35, 0.0)


def _obs(step: int, scene: str, *, lidar: bool = False) -> Observation:
    pos0 = np.array([[3.0, 0.5], [3.0, -0.5], [1.5, 2.5], [2.2, 2.7], [5.0, -2.0]])
    vel = np.array([[-1.0, 0.0], [-1.0, 0.0], [0.0, -1.2], [0.0, -1.2], [0.0, 0.0]])
    pos = pos0 + 0.1 * step * vel
    base = dict(t_s=0.1 * step, dt_s=0.1, robot_pos_m=np.zeros(2), robot_vel_mps=np.zeros(2),
                robot_heading_rad=0.0, goal_m=np.array([8.0, 0.0]), scene=scene)
    if lidar:
        scan, scan_vel = lidar_scan(np.zeros(2), pos, vel, np.random.default_rng(step))
        return Observation(**base, scan_m=scan, scan_vel_mps=scan_vel)
    return Observation(**base, ped_ids=np.arange(5), ped_pos_m=pos, ped_vel_mps=vel)


@pytest.mark.parametrize("scene", SCENES)
def test_committed_checkpoint_loads_and_plans_a_step_in_seconds(scene):
    path = checkpoint_path(scene)
    assert path.stat().st_size <= 5 * 1024**2
    net, meta = load_checkpoint(path)
    assert meta["train"]["heldout"] == scene
    assert all(f"train_{s}" in meta["counts"] for s in SCENES if s != scene)
    assert f"train_{scene}" not in meta["counts"]  # never trained on its held-out scene
    factor = load_factor()
    t0 = time.perf_counter()
    planner = make_planner("group-conv")
    planner.reset(scene=scene, goal_m=np.array([8.0, 0.0]), dt_s=0.1)
    for step in range(3):
        result = planner.act(_obs(step, scene))
    # seconds on an idle machine; the bound scales with the load measured here (tests/timing.py)
    assert time.perf_counter() - t0 < scaled_s(0.0, slack_s=15.0, factor=max(factor, load_factor()))
    a = result.action
    assert isinstance(a, HolonomicAction)
    assert np.hypot(a.vx_mps, a.vy_mps) <= 1.75 + 1e-9
    # the model's polygons, not the linear fallback, are what the MPC scored: 3 groups
    assert planner.last_shapes_ is not None and planner.last_shapes_.shape[:2] == (8, 3)


def test_group_conv_runs_on_lidar_too():
    assert get_spec("group-conv").perceptions == ("perfect", "lidar")
    planner = make_planner("group-conv")
    planner.reset(scene="eth", goal_m=np.array([8.0, 0.0]), dt_s=0.1)
    for step in range(3):
        a = planner.act(_obs(step, "eth", lidar=True)).action
    assert np.hypot(a.vx_mps, a.vy_mps) <= 1.75 + 1e-9


def test_the_trained_model_beats_an_untrained_one():
    seqs = walking_groups(24, seed=11)
    trained = GroupConvPredictor(cached_net(checkpoint_path("zara1")))
    torch.manual_seed(0)
    untrained = GroupConvPredictor(GroupConvNet().eval())
    a = evaluate_iou(trained, seqs)
    b = evaluate_iou(untrained, seqs)
    assert a.iou_conv.mean() > b.iou_conv.mean() + 0.1
    assert a.iou_conv.mean() > 0.6
    # walking straight is what the linear shift gets right: it is the yardstick, near 1
    assert a.iou_linear.min() > 0.95


def test_a_missing_checkpoint_fails_at_reset_with_the_command_to_train_it(tmp_path):
    stages = PipelineStages(NestedDbscan(), ConvHulls(options=(("directory", str(tmp_path)),)),
                            MemberPasts())
    planner = PipelinePlanner(name="group-conv", perceptions=("perfect",), stages=stages)
    with pytest.raises(DataFileError, match="crowdnav train conv --heldout univ"):
        planner.reset(scene="univ", goal_m=np.array([8.0, 0.0]), dt_s=0.1)


def test_member_pasts_pad_unknown_rows_by_hand():
    stage = MemberPastsStage()
    hist = np.full((1, 8, 2), np.nan)
    hist[0, 5:] = [[0.0, 0.0], [0.1, 0.0], [0.2, 0.0]]  # seen for 3 steps, walking +x at 1 m/s
    out = stage.predict(np.array([[0.2, 0.0]]), np.zeros((1, 2)), hist, 0.1)
    np.testing.assert_allclose(out[0, :, 0], 0.1 * np.arange(-5, 3), atol=1e-12)
    assert stage.predict(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 8, 2)), 0.1).shape == (
        0, 8, 2)


def test_a_group_too_big_for_the_image_is_shifted_linearly():
    # four people in a row 1.9 m apart (one group: the 2 m position eps chains them): 5.7 m
    # long, beyond the 6.4 m image once the eggs and the walk are added
    pos = np.array([[0.0, 0.0], [1.9, 0.0], [3.8, 0.0], [5.7, 0.0], [0.0, 10.0]])
    vel = np.array([[0.0, 1.0]] * 4 + [[1.0, 0.0]])
    labels = np.array([0, 0, 0, 0, 1])
    rep = ConvHullRepresentation(EGG, GroupConvPredictor(GroupConvNet().eval()), 0.1)
    layout = rep.build(Entities(pos, vel, False), labels, np.zeros(2))
    pasts = pos[:, None, :] + 0.1 * np.arange(-7, 1)[None, :, None] * vel[:, None, :]
    shapes = layout.at_steps(pasts)
    linear = shift_shapes(layout.hull.hulls_m, layout.group_vel_mps, dt_s=0.1, horizon=8)
    assert shapes.shape[:2] == (8, 2)
    np.testing.assert_allclose(shapes[:, 0, : linear.shape[2]], linear[:, 0])
    assert rep.fallback_[1] == 16 and rep.fallback_[0] >= 8  # group 0 on all 8 steps


def test_a_big_group_is_rasterised_from_its_outline():
    # 120 scan-point-like entities on a disc of radius 1.5 m, walking together: the outline
    # (members extreme now in 64 directions) gives the same past hulls as every member
    rng = np.random.default_rng(2)
    r, a = 1.5 * np.sqrt(rng.random(120)), rng.uniform(0, 2 * np.pi, 120)
    pos = np.stack([r * np.cos(a), r * np.sin(a)], axis=1)
    vel = np.tile([0.8, 0.3], (120, 1))
    rep = ConvHullRepresentation(EggSpec(20, 0.35, 0.5), GroupConvPredictor(GroupConvNet()), 0.1)
    layout = rep.build(Entities(pos, vel, True), np.zeros(120, np.int64), np.zeros(2))
    pasts = pos[:, None, :] + 0.1 * np.arange(-7, 1)[None, :, None] * vel[:, None, :]
    fast = layout.past_hulls(pasts, np.array([0]))
    eggs = EggSpec(20, 0.35, 0.5).boundary(pasts, np.broadcast_to(vel[:, None], pasts.shape))
    full = group_support_hulls(eggs, np.arange(120)[None])
    assert fast.shape == full.shape == (1, 8, 64, 2)
    assert iou(fast[0], full[0], res_m=0.01).min() > 0.98


def test_flow_pasts_by_hand():
    out = flow_pasts(np.array([[1.0, 0.0]]), np.array([[1.0, -2.0]]), 3, 0.1)
    np.testing.assert_allclose(out[0], [[0.8, 0.4], [0.9, 0.2], [1.0, 0.0]], atol=1e-12)


def _scan_pair() -> tuple[Entities, np.ndarray, np.ndarray]:
    """The scan of a pair walking +x at 1.2 m/s 3 m ahead, and jumping point tracks: each
    point's past is that of one point of the pair, jittered by up to 0.2 m (as nearest-neighbour
    matching of scan points gives them)."""
    people = np.array([[3.0, 0.3], [3.0, -0.3]])
    vel = np.array([[1.2, 0.0], [1.2, 0.0]])
    scan, scan_vel = lidar_scan(np.zeros(2), people, vel, np.random.default_rng(0))
    rng = np.random.default_rng(1)
    shared = scan[:1, None] + 0.1 * np.arange(-7, 1)[None, :, None] * scan_vel[:1, None]
    tracks = shared + rng.uniform(-0.2, 0.2, (scan.shape[0], 8, 2))
    tracks[:, -1] = scan
    return Entities(scan, scan_vel, True), np.zeros(scan.shape[0], np.int64), tracks


def test_scan_points_pasts_come_from_their_flow_not_their_tracks():
    entities, labels, tracks = _scan_pair()
    rep = ConvHullRepresentation(EggSpec(20, 0.35, 0.5),
                                 GroupConvPredictor(cached_net(checkpoint_path("zara2"))), 0.1)
    layout = rep.build(entities, labels, np.zeros(2))
    assert layout.from_flow
    flow = flow_pasts(entities.pos_m, entities.vel_mps, 8, 0.1)
    np.testing.assert_allclose(layout.at_steps(tracks), layout.at_steps(flow))
    # the past spaces are the space now, moved back along the flow: same area at every step
    past = layout.past_hulls(flow, np.array([0]))[0]  # (8, 64, 2)
    now = layout.hull.hulls_m[0]
    assert np.allclose(_area(past), _area(now), rtol=0.01)  # (64-direction support hulls)
    # and the forecast stays near the size of the space now; the jumping tracks made the model
    # forecast a swelling space (the time-outs of the LiDAR benchmark)
    forecast = _area(layout.at_steps(tracks)[-1, 0])
    assert 0.5 * _area(now) < forecast < 2.0 * _area(now)
    old = dataclasses.replace(layout, from_flow=False)
    assert _area(old.at_steps(tracks)[-1, 0]) > 2.0 * _area(now)


def test_pedestrians_pasts_are_their_tracks():
    pos = np.array([[3.0, 0.3], [3.0, -0.3]])
    vel = np.array([[1.2, 0.0], [1.2, 0.0]])
    rep = ConvHullRepresentation(EGG, GroupConvPredictor(cached_net(checkpoint_path("zara2"))),
                                 0.1)
    layout = rep.build(Entities(pos, vel, False), np.zeros(2, np.int64), np.zeros(2))
    assert not layout.from_flow
    walked = flow_pasts(pos, vel, 8, 0.1)
    turned = walked.copy()
    turned[:, :4, 1] += 0.3  # came in from the side
    assert not np.allclose(layout.at_steps(walked), layout.at_steps(turned))


def _area(poly: np.ndarray) -> np.ndarray:
    x, y = poly[..., 0], poly[..., 1]
    return 0.5 * np.abs(np.sum(x * np.roll(y, -1, -1) - np.roll(x, -1, -1) * y, axis=-1))
