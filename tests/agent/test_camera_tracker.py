"""The sim field's camera tracker (planners.agent.tracking.CameraTracker) and the sim robot's
``--sim-camera``: the people crowdattn-rl runs on, as on the field robot."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planners.agent.backends import make_backend
from planners.agent.backends.base import People, RunSetup
from planners.agent.backends.sim import SimBackend, SimRobotConfig
from planners.agent.tracking import CameraTracker, match_tracks
from planners.camera import FIELD_CAMERA, CameraConfig
from planners.types import UnicycleAction

ROBOT = np.array([0.0, 0.0, 0.0])


def _walkers(k: int) -> People:
    """Two people walking at (0, 1) and (-1, 0) m/s, seen every 0.1 s (frame k)."""
    start = np.array([[3.0, 1.0], [3.0, -2.0]])
    vel = np.array([[0.0, 1.0], [-1.0, 0.0]])
    return People(np.array([7, 8]), start + vel * 0.1 * k, vel)


def test_match_tracks_nearest_within_the_gate_each_id_once() -> None:
    prev = np.array([[0.0, 0.0], [1.0, 0.0]])
    ids, nxt = match_tracks(prev, np.array([4, 5]), np.array([[0.9, 0.0], [0.2, 0.0],
                                                              [0.5, 3.0]]),
                            gate_m=1.0, next_id=10)
    assert ids.tolist() == [5, 4, 10] and nxt == 11
    ids, nxt = match_tracks(prev, np.array([4, 5]), np.array([[0.1, 0.0], [0.15, 0.0]]),
                            gate_m=1.0, next_id=10)
    # both nearest to track 4: the closer one takes it, the other starts a new track (the
    # scan tracker's rule: only the nearest track is a candidate)
    assert ids.tolist() == [4, 10] and nxt == 11


def test_a_perfect_camera_keeps_ids_and_its_velocity_converges_as_computed() -> None:
    tracker = CameraTracker(CameraConfig(), np.random.default_rng(0), smoothing=0.5)
    out = [tracker.update(_walkers(k), t_s=0.1 * k, robot_pose=ROBOT) for k in range(4)]
    assert all(o.ids.tolist() == out[0].ids.tolist() for o in out)
    np.testing.assert_allclose(out[0].vel_mps, 0.0)  # a new track: velocity unknown
    true = _walkers(0).vel_mps
    # exponential average of exact finite differences: (1 - 0.5^k) of the true velocity
    for k in (1, 2, 3):
        np.testing.assert_allclose(out[k].vel_mps, (1 - 0.5**k) * true, atol=1e-9)
    np.testing.assert_allclose(out[3].pos_m, _walkers(3).pos_m)


def test_field_of_view_dropouts_and_id_switches() -> None:
    # heading +x, 90 deg: (3, 1) is in view (18 deg), (3, -2) too (34 deg); heading +y: neither
    cam = CameraConfig(fov_deg=90.0)
    t = CameraTracker(cam, np.random.default_rng(0))
    assert t.update(_walkers(0), t_s=0.0, robot_pose=ROBOT).n == 2
    t.reset()
    assert t.update(_walkers(0), t_s=0.0, robot_pose=np.array([0, 0, math.pi / 2])).n == 0
    # every frame a new id
    t = CameraTracker(CameraConfig(p_id_switch=1.0), np.random.default_rng(0))
    ids = [t.update(_walkers(k), t_s=0.1 * k, robot_pose=ROBOT).ids.tolist() for k in range(3)]
    assert len({i for row in ids for i in row}) == 6
    # a track missed for a few frames comes back under its id; after max_missed it is new
    t = CameraTracker(CameraConfig(), np.random.default_rng(0), max_missed=2)
    first = t.update(_walkers(0), t_s=0.0, robot_pose=ROBOT).ids.tolist()
    gone = People(np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros((0, 2)))
    t.update(gone, t_s=0.1, robot_pose=ROBOT)
    t.update(gone, t_s=0.2, robot_pose=ROBOT)
    assert t.update(_walkers(3), t_s=0.3, robot_pose=ROBOT).ids.tolist() == first
    for k in (4, 5, 6):
        t.update(gone, t_s=0.1 * k, robot_pose=ROBOT)
    assert not set(t.update(_walkers(7), t_s=0.7, robot_pose=ROBOT).ids.tolist()) & set(first)


def test_noisy_camera_velocity_is_near_the_walking_velocity() -> None:
    t = CameraTracker(CameraConfig(noise_m=0.05), np.random.default_rng(2), smoothing=0.3)
    vel = [t.update(_walkers(k), t_s=0.1 * k, robot_pose=ROBOT).vel_mps for k in range(60)]
    mean = np.mean(vel[20:], axis=0)
    np.testing.assert_allclose(mean, _walkers(0).vel_mps, atol=0.15)


def test_sim_camera_gives_people_tracked_and_leaves_the_scan_as_it_was(agent_settings) -> None:
    setup = RunSetup("cross", (0, 1, 2), (1.0, 4.5, 0.0), (9.0, 4.5), seed=5, dt_s=0.1)
    plain, cam = SimBackend(), SimBackend(SimRobotConfig(camera=FIELD_CAMERA))
    a, b = plain.reset(setup), cam.reset(setup)
    assert a.people_tracked is None and b.people_tracked is not None
    for _ in range(15):
        for backend in (plain, cam):
            backend.command(UnicycleAction(0.5, 0.2))
        a, b = plain.observe(), cam.observe()
        np.testing.assert_array_equal(a.scan_m, b.scan_m)
        np.testing.assert_array_equal(a.people_truth.pos_m, b.people_truth.pos_m)
        tracked = b.people_tracked
        assert tracked is not None and tracked.n <= b.people_truth.n
        rel = tracked.pos_m - b.xy
        bearing = np.abs((np.arctan2(rel[:, 1], rel[:, 0]) - b.heading_rad + np.pi)
                         % (2 * np.pi) - np.pi)
        assert np.all(bearing <= math.radians(45) + 0.05)  # 5 cm noise at >= 1 m
    assert make_backend(agent_settings(sim_camera=True)).config.camera == FIELD_CAMERA
    assert make_backend(agent_settings()).config.camera is None


def test_same_seed_same_camera_people() -> None:
    setup = RunSetup("flow", (2, 0, 1), (1.0, 4.5, 0.0), (9.0, 4.5), seed=9, dt_s=0.1)
    runs = []
    for _ in range(2):
        backend = SimBackend(SimRobotConfig(camera=FIELD_CAMERA))
        backend.reset(setup)
        rows = []
        for _ in range(20):
            backend.command(UnicycleAction(0.6, 0.0))
            rows.append(backend.observe().people_tracked.rows())
        runs.append(rows)
    assert runs[0] == runs[1] and any(runs[0])


@pytest.mark.parametrize("smoothing", [0.0, 1.5])
def test_bad_smoothing_is_rejected(smoothing: float) -> None:
    with pytest.raises(ValueError, match="smoothing"):
        CameraTracker(CameraConfig(), np.random.default_rng(0), smoothing=smoothing)
