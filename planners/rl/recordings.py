"""ETH/UCY recordings the crowdattn-rl training may replay, and the leakage guard.

The benchmark's 732 offline trials (``shared/benchmarks/gmpc_v1_trials.csv``; its 100-trial
tuning list ``gmpc_v1_tune_trials.csv`` is a subset of them) replay five recordings: ETH
(``seq_eth``), HOTEL (``seq_hotel``), ZARA1 (``crowds_zara01``), ZARA2 (``crowds_zara02``) and
UNIV (``students003``). A trial's *window* is its recording's 10 Hz frames
``start_frame - margin .. start_frame + time_limit_steps + margin`` (6 x travel time, the
paper's limit; ``margin`` 10 frames = 1 s either side, so no velocity of a window row is
derived from a training row either).

Training recordings (:data:`RECORDINGS`), each a :class:`Trajectories` at 10 Hz:

- ``students001`` (UNIV's place, another time: same camera, same homography), ``uni_examples``
  (the same place, a third time), ``zara03`` (ZARA1/ZARA2's place, another time),
  ``arxiepiskopi1`` (another place; its ``.vsp`` holds metres, not pixels: a walker's median
  speed in those units is ~1.2 / s, see :func:`load_recording`): none of them is replayed by
  any trial;
- ``eth-outside`` / ``hotel-outside``: the ETH and HOTEL pedestrians whose whole track lies
  outside every test window of their recording (the same recording as the test, other
  people and other times).

Splits: ``students001`` and ``zara03`` keep the people whose track ends before 75 % of the
recording for training and those that start after it for validation (people crossing the cut
are dropped, so no person is in both); the other recordings are training only.

:func:`training_rows` lists every (recording, frame, pedestrian) the training can use;
:func:`check_no_leakage` asserts that none of them is a frame of a test trial's window in the
test's own recording, and (content check) that no training row repeats a test-window row's
position and velocity (a recording copied under another name would be caught).
"""

from __future__ import annotations

import functools
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from planners.errors import ConfigError, CrowdNavError
from planners.sim.datasets import (
    SIM_DT_S,
    _read_vsp,
    interpolate_tracks,
    load_scene,
    load_spec,
    make_trajectories,
    resolve_root,
)
from planners.sim.scenes import SceneSpec
from planners.sim.trials import load_gmpc_trials
from planners.types import SCENES, BenchmarkTrial, Trajectories

Split = Literal["train", "val"]
WINDOW_MARGIN_FRAMES = 10
VALIDATION_SHARE = 0.25
_UCY = "raw/ucy_dataset"


@dataclass(frozen=True)
class RecordingSpec:
    """One training recording: raw file, its kind, and how it relates to the test scenes.

    ``source_scene``: the benchmark scene whose recording this is (``eth-outside`` /
    ``hotel-outside``), else None. ``same_place_as``: benchmark scenes filmed at the same place
    at another time. ``has_validation``: the last 25 % is the validation split.
    """

    name: str
    raw_path: str
    kind: Literal["ucy", "ucy-metres", "outside"]
    source_scene: str | None = None
    same_place_as: tuple[str, ...] = ()
    has_validation: bool = False


RECORDINGS: dict[str, RecordingSpec] = {
    "students001": RecordingSpec(
        "students001", f"{_UCY}/university_students/data_university_students/students001.vsp",
        "ucy", same_place_as=("univ",), has_validation=True),
    "zara03": RecordingSpec(
        "zara03", f"{_UCY}/zara/data_zara/crowds_zara03.vsp", "ucy",
        same_place_as=("zara1", "zara2"), has_validation=True),
    "uni_examples": RecordingSpec(
        "uni_examples", f"{_UCY}/university_students/data_university_students/uni_examples.vsp",
        "ucy", same_place_as=("univ",)),
    "arxiepiskopi1": RecordingSpec(
        "arxiepiskopi1", f"{_UCY}/arxiepiskopi/data_arxiepiskopi/arxiepiskopi1.vsp",
        "ucy-metres"),
    "eth-outside": RecordingSpec("eth-outside", "", "outside", source_scene="eth",
                                 same_place_as=("eth",)),
    "hotel-outside": RecordingSpec("hotel-outside", "", "outside", source_scene="hotel",
                                   same_place_as=("hotel",)),
}
TEST_RECORDING = {"eth": "seq_eth", "hotel": "seq_hotel", "zara1": "crowds_zara01",
                  "zara2": "crowds_zara02", "univ": "students003"}


def benchmark_trials(benchmarks: str | Path | None = None) -> list[BenchmarkTrial]:
    """The 732 benchmark trials (time limit 6 x travel, HOTEL on its true time base)."""
    path = None if benchmarks is None else Path(benchmarks) / "gmpc_v1_trials.csv"
    return load_gmpc_trials(path, time_factor=6.0)


def trial_windows(
    trials: Iterable[BenchmarkTrial], n_frames: dict[str, int],
    margin_frames: int = WINDOW_MARGIN_FRAMES,
) -> dict[str, np.ndarray]:
    """Per test scene, a bool mask over its frames ``0 .. n_frames[scene] - 1``: True inside
    some trial's window (module docstring)."""
    out = {s: np.zeros(n, bool) for s, n in n_frames.items()}
    for t in trials:
        if t.scene not in out:
            raise ConfigError(f"trial {t.trial_id}: scene {t.scene!r} has no frame count")
        lo = max(0, t.start_frame - margin_frames)
        out[t.scene][lo: t.start_frame + t.time_limit_steps + margin_frames + 1] = True
    return out


def _subset(traj: Trajectories, keep: np.ndarray, name: str) -> Trajectories:
    return make_trajectories(name, traj.dt_s, traj.frame[keep], traj.ped_id[keep],
                             traj.pos_m[keep], vel_mps=traj.vel_mps[keep])


def _ucy(spec: RecordingSpec, root: Path) -> Trajectories:
    if spec.kind == "ucy":
        scene = SceneSpec(name=spec.name, region_m=((0.0, 0.0), (1.0, 1.0)),
                          flow_pair=((0.0, 0.0), (1.0, 0.0)), cross_pair=((0.0, 0.0), (0.0, 1.0)),
                          raw_path=spec.raw_path, kind="ucy", video_fps=25.0, reference_fps=25.0)
        return load_spec(scene, root)
    frame, ped, xy = _read_vsp((root / spec.raw_path).resolve())
    f, p, pos = interpolate_tracks(frame / 25.0, ped, xy, SIM_DT_S)
    return make_trajectories(spec.name, SIM_DT_S, f, p, pos)


@functools.lru_cache(maxsize=16)
def _load(name: str, root: Path, benchmarks: Path | None, margin: int) -> Trajectories:
    spec = RECORDINGS[name]
    if spec.kind != "outside":
        return _ucy(spec, root)
    assert spec.source_scene is not None
    traj = load_scene(spec.source_scene, root)
    windows = trial_windows(
        [t for t in benchmark_trials(benchmarks) if t.scene == spec.source_scene],
        {spec.source_scene: traj.n_frames}, margin)[spec.source_scene]
    touched = np.unique(traj.ped_id[windows[traj.frame]])
    return _subset(traj, ~np.isin(traj.ped_id, touched), name)


def load_recording(
    name: str, root: str | Path | None = None, *, split: Split | None = None,
    benchmarks: str | Path | None = None, margin_frames: int = WINDOW_MARGIN_FRAMES,
) -> Trajectories:
    """A training recording (:data:`RECORDINGS`), whole (``split=None``) or one split.

    ``benchmarks``: folder of ``gmpc_v1_trials.csv`` (default the shared one), needed for the
    ``*-outside`` recordings. A recording without a validation split has no ``val`` people.
    """
    if name not in RECORDINGS:
        raise ConfigError(f"unknown recording {name!r}; known: {', '.join(RECORDINGS)}")
    bench = None if benchmarks is None else Path(benchmarks).resolve()
    traj = _load(name, resolve_root(root).resolve(), bench, int(margin_frames))
    if split is None:
        return traj
    if split not in ("train", "val"):
        raise ConfigError(f"split must be train or val, got {split!r}")
    if not RECORDINGS[name].has_validation:
        return traj if split == "train" else _subset(traj, np.zeros(len(traj.frame), bool), name)
    cut = int(round((1.0 - VALIDATION_SHARE) * traj.n_frames))
    ids, inv = np.unique(traj.ped_id, return_inverse=True)
    first = np.full(ids.size, np.iinfo(np.int64).max)
    last = np.full(ids.size, -1)
    np.minimum.at(first, inv, traj.frame)
    np.maximum.at(last, inv, traj.frame)
    keep_ped = last < cut if split == "train" else first >= cut
    return _subset(traj, keep_ped[inv], name)


def training_rows(
    root: str | Path | None = None, benchmarks: str | Path | None = None,
    recordings: Sequence[str] = tuple(RECORDINGS),
) -> list[tuple[str, Trajectories]]:
    """Every training recording's ``train`` split: the (recording, frame, pedestrian) rows the
    training can use, as ``(name, Trajectories)``."""
    return [(n, load_recording(n, root, split="train", benchmarks=benchmarks))
            for n in recordings]


def _row_keys(traj: Trajectories) -> np.ndarray:
    """int64 key of (x mm, y mm, vx cm/s, vy cm/s) per row."""
    p = np.round(traj.pos_m * 1000).astype(np.int64) + 50_000
    v = np.clip(np.round(traj.vel_mps * 100).astype(np.int64) + 500, 0, 999)
    return ((p[:, 0] * 100_000 + p[:, 1]) * 1000 + v[:, 0]) * 1000 + v[:, 1]


@dataclass(frozen=True)
class LeakageReport:
    """What :func:`check_no_leakage` looked at: training rows per recording, test-window rows
    per scene, and the offending rows found (both must be 0)."""

    training_rows: dict[str, int]
    window_rows: dict[str, int]
    in_window: int
    content_matches: int


def check_no_leakage(
    root: str | Path | None = None, benchmarks: str | Path | None = None,
    extra_trials: Iterable[BenchmarkTrial] = (), margin_frames: int = WINDOW_MARGIN_FRAMES,
) -> LeakageReport:
    """Assert that no training row lies in a test trial's window (module docstring).

    ``extra_trials`` (e.g. the tuning list) are added to the 732. Raises CrowdNavError naming
    the first offending (recording, frame, pedestrian).
    """
    scenes = {s: load_scene(s, root) for s in SCENES}
    trials = [*benchmark_trials(benchmarks), *extra_trials]
    windows = trial_windows(trials, {s: t.n_frames for s, t in scenes.items()}, margin_frames)
    window_rows = {s: scenes[s].frame[windows[s][scenes[s].frame]] for s in SCENES}
    window_keys = np.concatenate([
        _row_keys(_subset(scenes[s], windows[s][scenes[s].frame], s)) for s in SCENES])
    counts: dict[str, int] = {}
    in_window = matches = 0
    for name, traj in training_rows(root, benchmarks):
        counts[name] = len(traj.frame)
        src = RECORDINGS[name].source_scene
        if src is not None:
            bad = windows[src][traj.frame]
            if bad.any():
                i = int(np.flatnonzero(bad)[0])
                raise CrowdNavError(
                    f"leak: {name} frame {traj.frame[i]} pedestrian {traj.ped_id[i]} lies in "
                    f"a test window of {src}")
            in_window += int(bad.sum())
        hit = np.isin(_row_keys(traj), window_keys)
        if hit.any():
            i = int(np.flatnonzero(hit)[0])
            raise CrowdNavError(
                f"leak: {name} frame {traj.frame[i]} pedestrian {traj.ped_id[i]} repeats a "
                "test-window row (same position and velocity)")
        matches += int(hit.sum())
    return LeakageReport(counts, {s: len(r) for s, r in window_rows.items()}, in_window, matches)


def dataset_available(root: str | Path | None = None) -> bool:
    """Whether the shared ETH/UCY data can be read."""
    try:
        resolve_root(root)
    except CrowdNavError:
        return False
    return True
