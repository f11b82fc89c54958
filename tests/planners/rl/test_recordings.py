"""The leakage guard and the training recordings (issue 23, items 1-2), on the real data."""

from __future__ import annotations

import numpy as np
import pytest

from planners.errors import ConfigError, CrowdNavError
from planners.paths import benchmarks_root, dataset_root
from planners.rl import recordings as rc
from planners.sim.trials import load_gmpc_trials
from planners.types import BenchmarkTrial

needs_data = pytest.mark.skipif(
    dataset_root() is None or benchmarks_root() is None, reason="shared ETH/UCY data absent"
)


def _trial(scene: str, start: int, limit: int) -> BenchmarkTrial:
    return BenchmarkTrial(0, scene, "flow", (0.0, 0.0), (1.0, 0.0), start, limit)


def test_windows_cover_start_to_limit_plus_margin() -> None:
    w = rc.trial_windows([_trial("eth", 20, 5), _trial("eth", 3, 1)], {"eth": 40}, margin_frames=2)
    # trial 1: frames 18..27; trial 2: frames 1..6 (3 - 2 .. 3 + 1 + 2)
    assert np.flatnonzero(w["eth"]).tolist() == [1, 2, 3, 4, 5, 6, *range(18, 28)]
    with pytest.raises(ConfigError, match="hotel"):
        rc.trial_windows([_trial("hotel", 0, 1)], {"eth": 10})


@needs_data
def test_tuning_trials_are_a_subset_of_the_732() -> None:
    full = load_gmpc_trials()
    tune = load_gmpc_trials(tune=True)
    key = {(t.scene, t.start_m, t.goal_m, t.start_frame) for t in full}
    assert len(full) == 732 and len(tune) == 100
    assert all((t.scene, t.start_m, t.goal_m, t.start_frame) in key for t in tune)


@needs_data
def test_no_training_row_lies_in_a_test_window() -> None:
    tune = load_gmpc_trials(tune=True, time_factor=6.0)
    report = rc.check_no_leakage(extra_trials=tune)
    assert report.in_window == 0 and report.content_matches == 0
    # every training recording contributes rows; every test scene has window rows
    assert set(report.training_rows) == set(rc.RECORDINGS)
    assert min(report.training_rows.values()) > 1000
    assert report.training_rows["students001"] > 50_000
    assert min(report.window_rows.values()) > 10_000
    # the ETH/HOTEL people kept have no frame in any window of their recording
    for name in ("eth-outside", "hotel-outside"):
        scene = rc.RECORDINGS[name].source_scene
        assert scene is not None
        traj = rc.load_recording(name, split="train")
        trials = [t for t in rc.benchmark_trials() if t.scene == scene]
        win = rc.trial_windows(trials, {scene: int(traj.frame.max()) + 1})[scene]
        assert not win[traj.frame].any()
        assert np.unique(traj.ped_id).size >= 40


@needs_data
def test_the_guard_catches_a_window_over_training_people() -> None:
    """A trial added over the frames of a kept ETH person makes the guard fail, naming it."""
    traj = rc.load_recording("eth-outside", split="train")
    frame = int(traj.frame[len(traj.frame) // 2])
    with pytest.raises(CrowdNavError, match=r"leak: eth-outside frame \d+ pedestrian \d+"):
        rc.check_no_leakage(extra_trials=[_trial("eth", frame, 5)])


@needs_data
def test_validation_people_are_never_training_people() -> None:
    for name in ("students001", "zara03"):
        whole = rc.load_recording(name)
        train = rc.load_recording(name, split="train")
        val = rc.load_recording(name, split="val")
        assert not set(train.ped_id.tolist()) & set(val.ped_id.tolist())
        cut = round(0.75 * whole.n_frames)
        assert train.frame.max() < cut <= val.frame.min()
        assert val.frame.size > 0.1 * whole.frame.size
    assert rc.load_recording("uni_examples", split="val").frame.size == 0


@needs_data
def test_recordings_are_in_metres() -> None:
    """Median walking speed 0.5-2 m/s in every recording (arxiepiskopi1 is stored in metres,
    the others converted from pixels)."""
    for name in rc.RECORDINGS:
        traj = rc.load_recording(name)
        speed = np.hypot(*traj.vel_mps.T)
        assert 0.5 < np.median(speed[speed > 0.1]) < 2.0, name
