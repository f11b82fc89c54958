"""Benchmark trials: the G-MPC trial list and the paper's trial generator (REFERENCE.md §2).

Two sources of :class:`planners.types.BenchmarkTrial`:

* :func:`load_gmpc_trials` reads ``shared/benchmarks/gmpc_v1_trials.csv`` (732 trials) or the
  100-trial tuning list, labels Flow/Cross from the start/goal pair and moves HOTEL start
  frames onto the true 25 fps time base.
* :func:`generate_trials` applies the paper's rule to any :class:`Trajectories`: every 3 s
  (10 Hz frames 0, 30, 60, ...) a frame with >= 5 pedestrians inside the test region triggers
  one trial per direction of each start/goal pair; the robot starts earlier by its travel time
  to the region centre (``round(distance / v_max / dt)`` frames; trials that would start
  before frame 0 are dropped) and a trial is skipped when a pedestrian is within 1 m of the
  start at the robot's start frame. Order: flow forward, flow reversed, cross forward, cross
  reversed; trigger frames ascending within each. On the reference's time base this reproduces
  the CSV row for row (see ``docs/data.md``).

Time limit: ``time_factor * round(distance / v_max / dt)`` steps (factor 3 is the CSV column,
6 the paper's code).

``python -m planners.sim.trials --counts`` prints the per-scene counts.
"""

from __future__ import annotations

import argparse
import csv
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from planners.errors import ConfigError, CrowdNavError, DataFileError
from planners.paths import ENV_BENCHMARKS, benchmarks_root
from planners.sim.datasets import load_scene
from planners.sim.scenes import SCENE_SPECS, Pair, Point, SceneSpec, scene_spec
from planners.types import SCENES, BenchmarkTrial, Task, Trajectories

DT_S = 0.1
V_MAX_MPS = 1.75
GMPC_FILE = "gmpc_v1_trials.csv"
GMPC_TUNE_FILE = "gmpc_v1_tune_trials.csv"
CSV_COLUMNS: tuple[str, ...] = (
    "scene",
    "start_x_m",
    "start_y_m",
    "goal_x_m",
    "goal_y_m",
    "start_frame_10hz",
    "time_limit_steps",
)
REFERENCE_FPS_HOTEL = 15.0
"""The frame rate the reference loader wrongly assumes for HOTEL (true: 25)."""


def _round_half_up(x: float) -> int:
    return int(math.floor(x + 0.5))


def travel_steps(
    start_m: Point, goal_m: Point, *, v_max_mps: float = V_MAX_MPS, dt_s: float = DT_S
) -> int:
    """Straight-line travel time from ``start_m`` to ``goal_m`` at ``v_max_mps``, in whole steps.

    ``round(distance / v_max / dt)`` (halves up), the rounding of the reference's time limit.
    """
    dist = math.hypot(goal_m[0] - start_m[0], goal_m[1] - start_m[1])
    return _round_half_up(dist / (v_max_mps * dt_s))


def time_limit_steps(
    start_m: Point,
    goal_m: Point,
    *,
    time_factor: float = 6.0,
    v_max_mps: float = V_MAX_MPS,
    dt_s: float = DT_S,
) -> int:
    """``time_factor`` x :func:`travel_steps` (rounded); factor 3 gives the CSV column."""
    if time_factor <= 0:
        raise ConfigError(f"time_factor must be positive, got {time_factor}")
    return _round_half_up(time_factor * travel_steps(start_m, goal_m, v_max_mps=v_max_mps,
                                                     dt_s=dt_s))


def task_of(spec: SceneSpec, start_m: Point, goal_m: Point, *, tol_m: float = 1e-6) -> Task | None:
    """``flow`` / ``cross`` when ``(start, goal)`` is a pair of ``spec`` in either direction."""
    for task, (a, b) in spec.pairs.items():
        for s, g in ((a, b), (b, a)):
            if math.dist(s, start_m) <= tol_m and math.dist(g, goal_m) <= tol_m:
                return task  # type: ignore[return-value]
    return None


# --------------------------------------------------------------------------- the CSV


def _resolve_csv(path: str | Path | None, tune: bool) -> Path:
    if path is not None:
        return Path(path)
    root = benchmarks_root()
    if root is None:
        raise CrowdNavError(
            "the benchmark trial lists are not found: they live in ../shared/benchmarks "
            f"(see its PROVENANCE.md); set the environment variable {ENV_BENCHMARKS} "
            "or pass an explicit path"
        )
    return root / (GMPC_TUNE_FILE if tune else GMPC_FILE)


def load_gmpc_trials(
    path: str | Path | None = None,
    *,
    time_factor: float = 6.0,
    tune: bool = False,
    true_time_base: bool = True,
) -> list[BenchmarkTrial]:
    """Read the G-MPC trial list (``gmpc_v1_trials.csv``, or the tuning list with ``tune``).

    Parameters
    ----------
    path : CSV file; default ``benchmarks_root() / gmpc_v1_trials.csv`` (or the tune file).
    time_factor : time limit = factor x straight-line travel steps at 1.75 m/s (the file's
        own column is factor 3 and is checked against, not used).
    tune : read ``gmpc_v1_tune_trials.csv`` instead.
    true_time_base : move HOTEL start frames onto the true 25 fps base
        (``round(f * 15 / 25)``); False keeps the reference's frame numbers.

    Returns
    -------
    One :class:`BenchmarkTrial` per row in file order, ``trial_id`` = row index (0-based),
    ``source`` = ``gmpc`` (``gmpc-tune`` for the tuning list).

    Raises
    ------
    DataFileError naming the line for a missing file, a wrong header, an unknown scene, a
    start/goal pair that is not one of the scene's pairs, a bad number, or a time limit that
    disagrees with the factor-3 rule.
    """
    csv_path = _resolve_csv(path, tune)
    if not csv_path.is_file():
        raise DataFileError(csv_path, "file not found")
    source = "gmpc-tune" if tune else "gmpc"
    trials: list[BenchmarkTrial] = []
    with csv_path.open(newline="") as fh:
        reader = csv.reader(fh)
        header = next(reader, None)
        if header is None or tuple(h.strip() for h in header) != CSV_COLUMNS:
            raise DataFileError(csv_path, f"expected the header {','.join(CSV_COLUMNS)}", line=1)
        for row in reader:
            line = reader.line_num
            if not row or all(not c.strip() for c in row):
                continue
            trials.append(_parse_row(
                csv_path, line, row, trial_id=len(trials), time_factor=time_factor,
                true_time_base=true_time_base, source=source,
            ))
    return trials


def _parse_row(
    path: Path,
    line: int,
    row: list[str],
    *,
    trial_id: int,
    time_factor: float,
    true_time_base: bool,
    source: str,
) -> BenchmarkTrial:
    if len(row) != len(CSV_COLUMNS):
        raise DataFileError(path, f"expected {len(CSV_COLUMNS)} columns, got {len(row)}", line)
    scene = row[0].strip()
    if scene not in SCENES:
        raise DataFileError(path, f"expected a scene in {', '.join(SCENES)}, got {scene!r}", line)
    try:
        sx, sy, gx, gy = (float(c) for c in row[1:5])
        frame, limit = int(row[5]), int(row[6])
    except ValueError:
        raise DataFileError(
            path, "expected 4 numbers then 2 integers after the scene", line
        ) from None
    spec = scene_spec(scene)
    start, goal = (sx, sy), (gx, gy)
    task = task_of(spec, start, goal)
    if task is None:
        raise DataFileError(path, f"start {start} / goal {goal} is not a {scene} pair", line)
    if frame < 0:
        raise DataFileError(path, f"expected a start frame >= 0, got {frame}", line)
    expected = time_limit_steps(start, goal, time_factor=3.0)
    if limit != expected:
        raise DataFileError(
            path, f"expected time_limit_steps {expected} (3 x travel steps), got {limit}", line
        )
    if true_time_base and spec.reference_fps != spec.video_fps:
        frame = _round_half_up(frame * spec.reference_fps / spec.video_fps)
    return BenchmarkTrial(
        trial_id=trial_id,
        scene=scene,
        task=task,
        start_m=start,
        goal_m=goal,
        start_frame=frame,
        time_limit_steps=time_limit_steps(start, goal, time_factor=time_factor),
        source=source,
    )


# --------------------------------------------------------------------------- the generator


def _directions(spec: SceneSpec) -> list[tuple[Task, Pair]]:
    out: list[tuple[Task, Pair]] = []
    for task, (a, b) in spec.pairs.items():
        out += [(task, (a, b)), (task, (b, a))]  # type: ignore[list-item]
    return out


def trigger_frames(
    traj: Trajectories, spec: SceneSpec, *, every_s: float = 3.0, min_peds: int = 5
) -> np.ndarray:
    """Frames ``0, every, 2 every, ...`` with at least ``min_peds`` people in the region.

    Returns (n,) int64 frame indices of ``traj`` (region bounds inclusive).
    """
    every = _round_half_up(every_s / traj.dt_s)
    if every < 1:
        raise ConfigError(f"every_s must be at least one frame, got {every_s}")
    (xmin, ymin), (xmax, ymax) = spec.region_m
    x, y = traj.pos_m[:, 0], traj.pos_m[:, 1]
    inside = (x >= xmin) & (x <= xmax) & (y >= ymin) & (y <= ymax) & (traj.frame % every == 0)
    counts = np.bincount(traj.frame[inside], minlength=traj.n_frames)
    return np.flatnonzero(counts >= min_peds).astype(np.int64)


def generate_trials(
    traj: Trajectories,
    spec: SceneSpec,
    *,
    time_factor: float = 6.0,
    every_s: float = 3.0,
    min_peds: int = 5,
    clearance_m: float = 1.0,
    v_max_mps: float = V_MAX_MPS,
) -> list[BenchmarkTrial]:
    """Trials of ``traj`` by the paper's rule (see the module docstring).

    Parameters
    ----------
    traj : pedestrian tracks (any ``dt_s``; the benchmark uses 10 Hz).
    spec : the scene's region and start/goal pairs.
    time_factor : time limit = factor x straight-line travel steps.
    every_s : spacing of candidate trigger frames (from frame 0).
    min_peds : people needed inside the region (bounds inclusive) at a trigger frame.
    clearance_m : a trial is skipped when someone is closer than this to the start at the
        robot's start frame.
    v_max_mps : robot speed for the lead time and the time limit.

    Returns
    -------
    Trials with ``trial_id`` 0.. in order flow, flow reversed, cross, cross reversed, and by
    trigger frame within each; ``source = "generated"``.
    """
    if min_peds < 1 or clearance_m < 0 or v_max_mps <= 0:
        raise ConfigError("min_peds >= 1, clearance_m >= 0 and v_max_mps > 0 are required")
    triggers = trigger_frames(traj, spec, every_s=every_s, min_peds=min_peds)
    centre = spec.region_centre_m
    trials: list[BenchmarkTrial] = []
    for task, (start, goal) in _directions(spec):
        lead = travel_steps(start, centre, v_max_mps=v_max_mps, dt_s=traj.dt_s)
        limit = time_limit_steps(start, goal, time_factor=time_factor, v_max_mps=v_max_mps,
                                 dt_s=traj.dt_s)
        for k in triggers:
            f = int(k) - lead
            if f < 0:
                continue
            _, pos, _ = traj.at(f)
            if pos.size and np.min(np.hypot(pos[:, 0] - start[0], pos[:, 1] - start[1])) < (
                clearance_m
            ):
                continue
            trials.append(BenchmarkTrial(
                trial_id=len(trials),
                scene=traj.scene if traj.scene else spec.name,
                task=task,
                start_m=(float(start[0]), float(start[1])),
                goal_m=(float(goal[0]), float(goal[1])),
                start_frame=f,
                time_limit_steps=limit,
                source="generated",
            ))
    return trials


def trials_for(
    scene: str,
    source: str = "gmpc",
    *,
    root: str | Path | None = None,
    time_factor: float = 6.0,
    seed: int = 0,
    trials_path: str | Path | None = None,
    hotel_fps: float | None = None,
) -> list[BenchmarkTrial]:
    """The trials of one scene for the benchmark runner.

    Parameters
    ----------
    scene : a name of :data:`planners.sim.scenes.SCENE_SPECS`.
    source : ``gmpc`` (the CSV rows of the scene, global ``trial_id`` kept, HOTEL on the true
        time base) or ``generated`` (:func:`generate_trials` on :func:`load_scene`). The
        synthetic scene is always ``generated``.
    root : dataset root for ``generated``.
    time_factor : time-limit factor (6 as in the paper's code).
    seed : synthetic-scene seed.
    trials_path : CSV for ``gmpc`` (default ``benchmarks_root() / gmpc_v1_trials.csv``).
    hotel_fps : frame rate for HOTEL when generating (default the true 25; 15 = reference).
    """
    spec = scene_spec(scene)
    if source not in ("gmpc", "generated"):
        raise ConfigError(f"unknown trial source {source!r}; known: gmpc, generated")
    if spec.kind == "synthetic" or source == "generated":
        fps = hotel_fps if scene == "hotel" else None
        traj = load_scene(scene, root, seed=seed, video_fps=fps)
        return generate_trials(traj, spec, time_factor=time_factor)
    return [t for t in load_gmpc_trials(trials_path, time_factor=time_factor)
            if t.scene == scene]


# --------------------------------------------------------------------------- counts


def _split(trials: Sequence[BenchmarkTrial]) -> tuple[int, int, int]:
    flow = sum(t.task == "flow" for t in trials)
    return len(trials), flow, len(trials) - flow


def count_table(root: str | Path | None = None, trials_path: str | Path | None = None) -> str:
    """Markdown table: per scene, gmpc / generated (true base) / generated (reference base)."""
    gmpc = load_gmpc_trials(trials_path)
    lines = [
        "| scene | gmpc (flow/cross) | generated, true base | generated, reference base |",
        "|---|---|---|---|",
    ]
    totals = np.zeros((3, 3), int)
    for scene in (*SCENES, "synthetic"):
        spec = SCENE_SPECS[scene]
        g = [t for t in gmpc if t.scene == scene]
        true = trials_for(scene, "generated", root=root)
        ref = (trials_for(scene, "generated", root=root, hotel_fps=REFERENCE_FPS_HOTEL)
               if spec.reference_fps != spec.video_fps else true)
        cells = [_split(g), _split(true), _split(ref)]
        if scene != "synthetic":
            totals += np.array(cells)
        lines.append(f"| {scene} | " + " | ".join(f"{n} ({f}/{c})" for n, f, c in cells) + " |")
    lines.append("| total (5 scenes) | " + " | ".join(
        f"{n} ({f}/{c})" for n, f, c in totals) + " |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m planners.sim.trials",
                                     description="benchmark trial lists")
    parser.add_argument("--counts", action="store_true",
                        help="print per-scene trial counts (gmpc CSV vs generated)")
    parser.add_argument("--dataset-root", default=None, help="ETH/UCY root (raw/, sgan_splits/)")
    parser.add_argument("--trials", default=None, help="gmpc_v1_trials.csv path")
    args = parser.parse_args(argv)
    if not args.counts:
        parser.print_help()
        return 2
    try:
        print(count_table(args.dataset_root, args.trials))
    except CrowdNavError as exc:
        print(f"error: {exc}")
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
