"""The simulation benchmark grid: planners x modes x perceptions x trials -> one Parquet table.

A :class:`BenchConfig` names the grid; :func:`expand_jobs` turns it into :class:`Job` records
(one per planner x mode x perception x trial, leaving out the perceptions a planner is not run
in) and :func:`run_bench` runs them, in-process (``workers=1``) or in worker processes, with a
progress bar.

Resumable: every finished job is stored at once as its own part file
``DIR/rows/<key>.parquet`` (written to a temporary name, then renamed), so a crash loses at most
the jobs in flight; a rerun into the same ``DIR`` skips every job whose part exists. At the end
the parts of the requested grid are consolidated into ``DIR/trials.parquet``, one row per
planner x setting x trial with every metric, the trial's fields, the setting, the planner's
resolved config (JSON), the job's seed and the code version.

The job key hashes everything the result depends on (planner and its resolved config, mode,
perception, trial, time factor, seed) except the code version. Each job's seed is derived from
``(seed, scene, trial_id)`` alone, so results do not depend on the number of workers or on
which other jobs share the run; all planners see the same seed on the same trial.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import hashlib
import json
import math
import os
import subprocess
import zlib
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from planners.errors import ConfigError, CrowdNavError
from planners.registry import PLANNERS, get_spec
from planners.types import MODES, PERCEPTIONS, SCENES, TASKS, BenchmarkTrial, Trajectories

SYNTHETIC_SCENES: tuple[str, ...] = ("synthetic",)
"""Scenes built into the code (no shared data needed); they have generated trials only."""
ALL_SCENES: tuple[str, ...] = SCENES + SYNTHETIC_SCENES
TRIAL_SOURCES: tuple[str, ...] = ("gmpc", "generated")

TRIALS_FILE = "trials.parquet"
ROWS_DIR = "rows"


class BenchJobError(CrowdNavError):
    """A benchmark job raised; the message names the job (finished jobs stay stored)."""


@dataclass(frozen=True)
class BenchConfig:
    """One benchmark grid.

    Attributes
    ----------
    planners : registry names (``planners.registry.PLANNERS``).
    scenes : ETH/UCY scenes (``eth`` ... ``univ``) and/or ``synthetic``.
    tasks : ``flow`` and/or ``cross``.
    modes : ``offline`` (pedestrians replay the data) and/or ``online`` (ORCA pedestrians).
    perceptions : ``perfect`` and/or ``lidar``.
    trials : trial source, ``gmpc`` (the 732 G-MPC trials) or ``generated`` (our generator).
    per_scenario : keep the first N trials of each scene x task in list order (None: all).
    trial_ids : keep only the trials whose ``trial_id`` (the row of the G-MPC list, or of the
        generated list) is listed (None: all).
    time_factor : time limit = factor x straight-line travel time at v_max (paper: 6).
    seed : base seed; each job's seed is derived from ``(seed, scene, trial_id)``.
    workers : worker processes; 1 runs every job in this process.
    dataset_root : ETH/UCY root (None: ``planners.paths.dataset_root()``).
    out : output directory (``trials.parquet``, ``rows/``, ``summary.csv``).
    """

    planners: tuple[str, ...]
    scenes: tuple[str, ...] = SCENES
    tasks: tuple[str, ...] = TASKS
    modes: tuple[str, ...] = ("offline",)
    perceptions: tuple[str, ...] = ("perfect",)
    trials: str = "gmpc"
    per_scenario: int | None = None
    trial_ids: tuple[int, ...] | None = None
    time_factor: float = 6.0
    seed: int = 0
    workers: int = 1
    dataset_root: str | None = None
    out: str = "out/bench"

    def __post_init__(self) -> None:
        for name in ("planners", "scenes", "tasks", "modes", "perceptions"):
            value = getattr(self, name)
            if isinstance(value, str) or not isinstance(value, Sequence):
                raise ConfigError(f"{name} must be a sequence of names, got {value!r}")
            object.__setattr__(self, name, tuple(value))
            if not value:
                raise ConfigError(f"{name} is empty")
            if len(set(value)) != len(value):
                raise ConfigError(f"{name} lists a name twice: {', '.join(value)}")
        for name in self.planners:
            get_spec(name)  # raises UnknownPlannerError listing the known names
        _check_names("scene", self.scenes, ALL_SCENES)
        _check_names("task", self.tasks, TASKS)
        _check_names("mode", self.modes, MODES)
        _check_names("perception", self.perceptions, PERCEPTIONS)
        _check_names("trial source", (self.trials,), TRIAL_SOURCES)
        if self.trials == "gmpc":
            synthetic = [s for s in self.scenes if s in SYNTHETIC_SCENES]
            if synthetic:
                raise ConfigError(
                    f"scene {synthetic[0]!r} has no G-MPC trials; use --trials generated"
                )
        if self.per_scenario is not None and self.per_scenario < 1:
            raise ConfigError(f"per_scenario must be >= 1, got {self.per_scenario}")
        if self.trial_ids is not None:
            object.__setattr__(self, "trial_ids", tuple(int(i) for i in self.trial_ids))
            if not self.trial_ids:
                raise ConfigError("trial_ids is empty")
        if not (math.isfinite(self.time_factor) and self.time_factor > 0):
            raise ConfigError(f"time_factor must be > 0, got {self.time_factor}")
        if self.workers < 1:
            raise ConfigError(f"workers must be >= 1, got {self.workers}")

    @property
    def out_dir(self) -> Path:
        return Path(self.out)


def _check_names(what: str, names: Iterable[str], known: Sequence[str]) -> None:
    for name in names:
        if name not in known:
            raise ConfigError(f"unknown {what} {name!r}; known: {', '.join(known)}")


@dataclass(frozen=True)
class Job:
    """One episode to run: a planner in one setting on one trial."""

    planner: str
    mode: str
    perception: str
    trial: BenchmarkTrial
    time_factor: float
    base_seed: int
    seed: int
    config_json: str
    dataset_root: str | None = None
    code_version: str = ""

    @property
    def key(self) -> str:
        """Stable id of the result (the part file's name); the code version is not in it."""
        t = self.trial
        ident = {
            "planner": self.planner,
            "config": self.config_json,
            "mode": self.mode,
            "perception": self.perception,
            "source": t.source,
            "scene": t.scene,
            "task": t.task,
            "trial_id": t.trial_id,
            "start_frame": t.start_frame,
            "start_m": list(t.start_m),
            "goal_m": list(t.goal_m),
            "time_limit_steps": t.time_limit_steps,
            "time_factor": self.time_factor,
            "seed": self.base_seed,
        }
        blob = json.dumps(ident, sort_keys=True).encode()
        return hashlib.sha1(blob).hexdigest()[:20]


@dataclass(frozen=True)
class BenchResult:
    """What :func:`run_bench` did."""

    config: BenchConfig
    trials: pd.DataFrame
    trials_path: Path
    n_jobs: int
    n_run: int
    n_skipped: int
    excluded: tuple[str, ...] = field(default_factory=tuple)


# --------------------------------------------------------------------------- trial selection


def job_seed(seed: int, scene: str, trial_id: int) -> int:
    """The per-job seed: a function of ``(seed, scene, trial_id)`` only (32-bit)."""
    ss = np.random.SeedSequence([int(seed), zlib.crc32(scene.encode()), int(trial_id)])
    return int(ss.generate_state(1)[0])


def load_trials(config: BenchConfig) -> list[BenchmarkTrial]:
    """The trials of ``config.scenes`` from ``config.trials``, in list order (scene by scene)."""
    from planners.sim.trials import trials_for

    out: list[BenchmarkTrial] = []
    for scene in config.scenes:
        out.extend(
            trials_for(
                scene,
                config.trials,  # type: ignore[arg-type]
                root=config.dataset_root,
                time_factor=config.time_factor,
                seed=config.seed,
            )
        )
    return out


def select_trials(
    trials: Sequence[BenchmarkTrial],
    *,
    scenes: Sequence[str] | None = None,
    tasks: Sequence[str] | None = None,
    per_scenario: int | None = None,
    trial_ids: Sequence[int] | None = None,
) -> list[BenchmarkTrial]:
    """Filter ``trials`` keeping their order.

    ``trial_ids`` keeps the listed ``trial_id`` values (an id not in ``trials`` raises
    ConfigError); then scenes and tasks filter; then ``per_scenario`` keeps the first N of each
    scene x task.
    """
    selected = list(trials)
    if trial_ids is not None:
        known = {t.trial_id for t in selected}
        missing = sorted(set(trial_ids) - known)
        if missing:
            lo, hi = (min(known), max(known)) if known else (0, -1)
            raise ConfigError(
                f"trial ids not in the trial list: {', '.join(map(str, missing))} "
                f"(the list has ids {lo}..{hi})"
            )
        wanted = set(trial_ids)
        selected = [t for t in selected if t.trial_id in wanted]
    if scenes is not None:
        selected = [t for t in selected if t.scene in scenes]
    if tasks is not None:
        selected = [t for t in selected if t.task in tasks]
    if per_scenario is not None:
        counts: dict[tuple[str, str], int] = {}
        kept: list[BenchmarkTrial] = []
        for t in selected:
            k = (t.scene, t.task)
            if counts.get(k, 0) < per_scenario:
                counts[k] = counts.get(k, 0) + 1
                kept.append(t)
        selected = kept
    return selected


def planner_config_json(name: str) -> str:
    """The planner's resolved configuration (``PlannerSpec.describe()``) as sorted JSON."""
    return json.dumps(get_spec(name).describe(), sort_keys=True, default=_json_default)


def _json_default(value: Any) -> Any:
    if isinstance(value, enum.Enum):
        return value.value
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (tuple, set, frozenset)):
        return list(value)
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return dataclasses.asdict(value)
    return repr(value)


def expand_jobs(
    config: BenchConfig, trials: Sequence[BenchmarkTrial], *, code_version: str = ""
) -> tuple[list[Job], list[str]]:
    """The grid as jobs (planner x mode x perception x trial, in that nesting order).

    ``trials`` must already be selected (:func:`select_trials`). Returns ``(jobs, excluded)``;
    ``excluded`` names each planner/perception pair left out because the planner's spec does not
    list that perception (e.g. ``"ped-linear/lidar"``).
    """
    jobs: list[Job] = []
    excluded: list[str] = []
    for name in config.planners:
        spec = PLANNERS[name]
        cfg = planner_config_json(name)
        for perception in config.perceptions:
            if perception not in spec.perceptions:
                excluded.append(f"{name}/{perception}")
                continue
            for mode in config.modes:
                for t in trials:
                    jobs.append(
                        Job(
                            planner=name,
                            mode=mode,
                            perception=perception,
                            trial=t,
                            time_factor=config.time_factor,
                            base_seed=config.seed,
                            seed=job_seed(config.seed, t.scene, t.trial_id),
                            config_json=cfg,
                            dataset_root=config.dataset_root,
                            code_version=code_version,
                        )
                    )
    return jobs, excluded


# --------------------------------------------------------------------------- running one job


@functools.lru_cache(maxsize=8)
def _trajectories(scene: str, root: str | None, seed: int) -> Trajectories:
    from planners.sim.datasets import load_scene

    return load_scene(scene, root, seed=seed)


@functools.lru_cache(maxsize=4)
def _env(
    scene: str, root: str | None, seed: int, *, mode: str, perception: str, kinematics: str
) -> Any:
    """One simulator per scene and setting in each process (``reset`` starts every trial)."""
    from planners.sim.env import CrowdEnv, SimConfig

    sim = SimConfig(mode=mode, perception=perception, kinematics=kinematics)  # type: ignore[arg-type]
    return CrowdEnv(_trajectories(scene, root, seed), sim)


def _flatten_metrics(metrics: Any) -> dict[str, Any]:
    if dataclasses.is_dataclass(metrics) and not isinstance(metrics, type):
        raw = dataclasses.asdict(metrics)
    else:
        raw = dict(metrics)
    flat: dict[str, Any] = {}
    for name, value in raw.items():
        if isinstance(value, Mapping):
            for sub, v in value.items():
                flat[f"{name}_{sub}"] = _plain(v)
        else:
            flat[name] = _plain(value)
    return flat


def _plain(value: Any) -> Any:
    if isinstance(value, enum.Enum):
        return value.value
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (np.ndarray, list, tuple)):
        return json.dumps(np.asarray(value).tolist())
    return value


def trial_fields(t: BenchmarkTrial) -> dict[str, Any]:
    """A trial's columns in the results table."""
    return {
        "trial_id": int(t.trial_id),
        "source": t.source,
        "scene": t.scene,
        "task": t.task,
        "start_x_m": float(t.start_m[0]),
        "start_y_m": float(t.start_m[1]),
        "goal_x_m": float(t.goal_m[0]),
        "goal_y_m": float(t.goal_m[1]),
        "start_frame": int(t.start_frame),
        "time_limit_steps": int(t.time_limit_steps),
    }


def run_job(job: Job) -> dict[str, Any]:
    """Run one episode and return its result row (the planner is built fresh)."""
    from planners.registry import make_planner
    from planners.sim.episode import run_episode

    planner = make_planner(job.planner)
    env = _env(job.trial.scene, job.dataset_root, job.base_seed, mode=job.mode,
               perception=job.perception, kinematics=planner.kinematics)
    result = run_episode(env, planner, job.trial, seed=job.seed)
    row: dict[str, Any] = {
        "planner": job.planner,
        "mode": job.mode,
        "perception": job.perception,
        **trial_fields(job.trial),
        "time_factor": float(job.time_factor),
        **_flatten_metrics(result.metrics),
        "planner_config": job.config_json,
        "base_seed": int(job.base_seed),
        "seed": int(job.seed),
        "code_version": job.code_version,
        "job_key": job.key,
    }
    return row


# --------------------------------------------------------------------------- storage


def rows_dir(out: str | Path) -> Path:
    return Path(out) / ROWS_DIR


def part_path(out: str | Path, key: str) -> Path:
    return rows_dir(out) / f"{key}.parquet"


def done_keys(out: str | Path) -> set[str]:
    """Keys of the jobs whose part file exists in ``out/rows``."""
    d = rows_dir(out)
    if not d.is_dir():
        return set()
    return {p.stem for p in d.glob("*.parquet")}


def write_part(out: str | Path, row: Mapping[str, Any]) -> Path:
    """Store one finished job atomically (temporary file, then rename)."""
    path = part_path(out, str(row["job_key"]))
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp")
    pq.write_table(pa.Table.from_pylist([dict(row)]), tmp)
    os.replace(tmp, path)
    return path


def consolidate(
    out: str | Path, keys: Sequence[str], *, fresh: Iterable[str] = ()
) -> pd.DataFrame:
    """The rows of ``keys`` in that order, also written to ``out/trials.parquet``.

    Rows come from the part files, except that a row already in the previous
    ``trials.parquet`` is taken from there (one read instead of one per part) unless its key is
    in ``fresh`` (rerun in this call) or its part file is gone.
    """
    path = Path(out) / TRIALS_FILE
    wanted = list(dict.fromkeys(keys))
    fresh_set = set(fresh)
    tables: list[pa.Table] = []
    reuse: set[str] = set()
    if path.is_file():
        previous = pq.read_table(path)
        if "job_key" in previous.column_names:
            stored = done_keys(out)
            reuse = (set(wanted) - fresh_set) & stored
            keep = pc.is_in(previous["job_key"], value_set=pa.array(sorted(reuse), pa.string()))
            previous = previous.filter(keep)
            reuse = set(previous["job_key"].to_pylist())
            tables.append(previous)
    tables.extend(pq.read_table(part_path(out, k)) for k in wanted if k not in reuse)
    if tables:
        table = pa.concat_tables(tables, promote_options="permissive")
        df = table.to_pandas()
        position = {k: i for i, k in enumerate(wanted)}
        df = df.iloc[np.argsort(df["job_key"].map(position).to_numpy(), kind="stable")]
        df = df.drop_duplicates("job_key").reset_index(drop=True)
    else:
        df = pd.DataFrame()
    tmp = path.with_name(f".{path.name}.tmp")
    df.to_parquet(tmp, index=False)
    os.replace(tmp, path)
    return df


def code_version() -> str:
    """``git describe --always --dirty --tags`` of the repository, else the package version."""
    from planners.paths import repo_root

    try:
        proc = subprocess.run(
            ["git", "describe", "--always", "--dirty", "--tags"],
            cwd=repo_root(),
            capture_output=True,
            text=True,
            timeout=10,
            check=False,
        )
        if proc.returncode == 0 and proc.stdout.strip():
            return proc.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        pass
    try:
        from importlib.metadata import version

        return f"crowdnav-study {version('crowdnav-study')}"
    except Exception:
        return "unknown"


# --------------------------------------------------------------------------- the grid


def plan_jobs(config: BenchConfig) -> tuple[list[Job], list[str]]:
    """Load and select the trials of ``config`` and expand the grid (see :func:`expand_jobs`)."""
    trials = select_trials(
        load_trials(config),
        scenes=config.scenes,
        tasks=config.tasks,
        per_scenario=config.per_scenario,
        trial_ids=config.trial_ids,
    )
    if not trials:
        raise ConfigError(
            f"no trials selected (scenes {', '.join(config.scenes)}, "
            f"tasks {', '.join(config.tasks)})"
        )
    return expand_jobs(config, trials, code_version=code_version())


def run_bench(
    config: BenchConfig,
    *,
    progress: bool = True,
    log: Callable[[str], None] | None = None,
    jobs: tuple[list[Job], list[str]] | None = None,
) -> BenchResult:
    """Run the grid of ``config``, skipping jobs already stored in ``config.out``.

    ``log`` receives one-line notes (excluded planner/perception pairs, skipped jobs).
    ``jobs`` replaces :func:`plan_jobs` (the output of :func:`expand_jobs`).
    """
    from tqdm import tqdm

    note = log or (lambda _msg: None)
    all_jobs, excluded = jobs if jobs is not None else plan_jobs(config)
    for pair in excluded:
        planner, perception = pair.split("/", 1)
        runs = ", ".join(PLANNERS[planner].perceptions)
        note(f"skipping {planner} with {perception} perception (it runs with: {runs})")
    if not all_jobs:
        raise ConfigError("no jobs: no planner runs in the requested perception settings")
    out = config.out_dir
    out.mkdir(parents=True, exist_ok=True)
    done = done_keys(out)
    # One job per key (two identical trials in a list would share one row).
    unique: dict[str, Job] = {}
    for j in all_jobs:
        unique.setdefault(j.key, j)
    todo = [j for k, j in unique.items() if k not in done]
    n_skipped = len(unique) - len(todo)
    if n_skipped:
        note(f"resuming: {n_skipped} of {len(unique)} jobs already stored in {rows_dir(out)}")
    bar = tqdm(total=len(todo), desc="bench", unit="trial", disable=not progress, leave=True)
    try:
        if config.workers == 1 or len(todo) <= 1:
            for j in todo:
                write_part(out, _run_named(j))
                bar.update(1)
        else:
            _run_pool(todo, config.workers, out, bar)
    finally:
        bar.close()
    df = consolidate(out, list(unique), fresh=[j.key for j in todo])
    return BenchResult(
        config=config,
        trials=df,
        trials_path=out / TRIALS_FILE,
        n_jobs=len(unique),
        n_run=len(todo),
        n_skipped=n_skipped,
        excluded=tuple(excluded),
    )


def _describe_job(j: Job) -> str:
    t = j.trial
    return f"{j.planner} {j.mode}/{j.perception} on {t.scene} {t.task} trial {t.trial_id}"


def _run_named(j: Job) -> dict[str, Any]:
    try:
        return run_job(j)
    except CrowdNavError:
        raise
    except Exception as exc:
        raise BenchJobError(f"{_describe_job(j)} failed: {type(exc).__name__}: {exc}") from exc


def _run_pool(todo: Sequence[Job], workers: int, out: Path, bar: Any) -> None:
    import multiprocessing as mp

    # fork keeps planners registered at run time (and the loaded modules) in the workers.
    methods = mp.get_all_start_methods()
    ctx = mp.get_context("fork" if "fork" in methods else None)
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx)
    try:
        futures: list[Future[dict[str, Any]]] = [pool.submit(_run_named, j) for j in todo]
        stored: set[Future[dict[str, Any]]] = set()
        for fut in as_completed(futures):  # each result is stored as soon as it arrives
            if fut.exception() is not None:
                for other in futures:  # keep what else has finished, then fail
                    if other not in stored and other.done() and not other.cancelled() \
                            and other.exception() is None:
                        write_part(out, other.result())
                raise fut.exception()  # type: ignore[misc]
            write_part(out, fut.result())
            stored.add(fut)
            bar.update(1)
    except BaseException:
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    pool.shutdown(wait=True)
