"""The matching simulation of a field study: its own protocol, in simulation.

For a study's planners (its conditions) :func:`run_matching` runs two parts into one folder:

- **field** (``DIR/field/``): every planner in the ``sim`` field scene
  (:mod:`planners.agent.backends.sim`), for each of the study's scenarios the simulator knows
  (``cross``, ``flow``), each assignment of the groups to the starting positions that the
  study's schedule uses (:attr:`MatchingConfig.assignments`, given by the app's design service:
  :func:`studyapp.services.design.planned_assignments`; without one, the 3 cyclic rotations,
  rotation ``r`` putting group ``g`` at position ``(g + r) % 3``), over ``seeds`` seeds. A run
  goes through the field robot's own agent code
  (:func:`planners.agent.app.start_run_from_request` on an :class:`~planners.agent.runner.Agent`
  that steps as fast as the planner allows: no wall-clock watchdog, no step deadline); its
  samples are the ones the field robot would send, and its metrics are the field trials' own
  (:func:`analysis.path_metrics.path_metrics`: duration, path length, minimum distance to
  the tracked people, planner step time). One typed :class:`FieldRun` record per run, stored
  at once as ``DIR/field/rows/<key>.parquet`` (the benchmark's part-file store,
  :mod:`analysis.bench.store`), consolidated into ``DIR/field/trials.parquet``. The same seed
  and rotation give every planner the same people.
- **benchmark** (``DIR/bench/``): the ETH/UCY benchmark for the same planners, offline with
  perfect perception, the first ``bench_per_scenario`` trials of each scene x task, through
  :func:`analysis.bench.run_bench` (its resumable ``rows/``, ``trials.parquet``, and its
  ``summary.csv``). Without the ETH/UCY data (or with ``bench_source="synthetic"``) the
  built-in synthetic scene with generated trials stands in, and :attr:`MatchingConfig.synthetic`
  says so.

With :attr:`MatchingConfig.camera` the sim robot also has the simulated camera tracker
(:data:`planners.camera.FIELD_CAMERA`), and planners on tracked people (crowdattn-rl) run on
its people, as on the field robot (``crowdnav field-eval --camera``).

Both parts skip what is already stored, so a rerun into the same folder resumes.
``DIR/summary.csv`` (:func:`summary_frame`) has one row per part x planner x scenario:
``n``, ``SR`` (share reaching the goal), ``collisions``, ``timeouts`` (counts), ``MinD_m``,
``PL_m``, ``duration_s`` (means over the runs), ``step_ms`` (mean planner step time). Plain
means over runs (the benchmark's own ``summary.csv`` keeps the paper's mean of scene means).

Every study planner runs by its registry name; ``runs_as`` (the planner that ran) equals
``planner`` (the column stays for summaries written while a stand-in ran for crowdattn-rl).

The package, one job a module: :mod:`analysis.matching.config` (:class:`MatchingConfig`, the
folders and columns), :mod:`analysis.matching.field` (the field runs),
:mod:`analysis.matching.collection` (the summary and the report's comparison); this module
runs both parts (:func:`run_matching`, :func:`collect`) and re-exports the public names.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import pandas as pd

from analysis.bench.config import BenchConfig
from analysis.bench.jobs import Job, plan_jobs
from analysis.bench.store import consolidate, done_keys, write_part
from analysis.matching.collection import (
    COMPARISON_COLUMNS,
    FIELD_DRIVE_BARS,
    field_drive_table,
    field_vs_simulation,
    load_summary,
    study_names,
    summary_frame,
    write_matching_summary,
)
from analysis.matching.config import (
    BENCH_DIR,
    FIELD_DIR,
    PARTS,
    SUMMARY_COLUMNS,
    SUMMARY_FILE,
    BenchSource,
    MatchingConfig,
    MatchingError,
)
from analysis.matching.field import FieldRun, FieldUnit, field_units, run_field_unit


# --------------------------------------------------------------------------- benchmark part
def bench_config(config: MatchingConfig) -> BenchConfig | None:
    """The benchmark grid of ``config`` (None when ``bench_per_scenario`` is 0 or no planner
    runs with perfect perception): offline, perfect perception, registered names."""
    from planners.agent.planning import registered_name
    from planners.registry import get_spec

    if config.bench_per_scenario == 0:
        return None
    names = tuple(dict.fromkeys(registered_name(p) for p in config.planners))
    names = tuple(n for n in names if "perfect" in get_spec(n).perceptions)
    if not names:
        return None
    common: dict[str, Any] = dict(
        planners=names, modes=("offline",), perceptions=("perfect",),
        per_scenario=config.bench_per_scenario, seed=config.base_seed, workers=1,
        out=str(config.out_dir / BENCH_DIR), dataset_root=config.dataset_root)
    if config.synthetic:
        return BenchConfig(scenes=("synthetic",), trials="generated", **common)
    return BenchConfig(trials="gmpc", **common)


def _bench_jobs(config: MatchingConfig) -> tuple[list[Job], list[str]] | None:
    bc = bench_config(config)
    return None if bc is None else plan_jobs(bc)


# --------------------------------------------------------------------------- running
@dataclass(frozen=True)
class MatchingResult:
    """What :func:`run_matching` stored: the two parts' tables and the summary."""

    config: MatchingConfig
    field: pd.DataFrame
    bench: pd.DataFrame
    summary: pd.DataFrame
    n_run: int
    n_skipped: int


def progress_counts(config: MatchingConfig,
                    bench_jobs: tuple[list[Job], list[str]] | None = None) -> tuple[int, int]:
    """(stored, total) runs of both parts, counted from the part files on disk."""
    units = field_units(config)
    stored = done_keys(config.out_dir / FIELD_DIR)
    done = sum(u.key in stored for u in units)
    total = len(units)
    jobs = bench_jobs if bench_jobs is not None else _bench_jobs(config)
    if jobs is not None:
        keys = {j.key for j in jobs[0]}
        done += len(keys & done_keys(config.out_dir / BENCH_DIR))
        total += len(keys)
    return done, total


def _field_table(config: MatchingConfig, units: Sequence[FieldUnit]) -> pd.DataFrame:
    out = config.out_dir / FIELD_DIR
    stored = done_keys(out)
    keys = [u.key for u in units if u.key in stored]
    return consolidate(out, keys) if keys else pd.DataFrame()


def run_matching(
    config: MatchingConfig,
    *,
    on_phase: Callable[[str], None] = lambda _phase: None,
    log: Callable[[str], None] = lambda _msg: None,
    progress: bool = False,
) -> MatchingResult:
    """Run (or resume) both parts of ``config`` and write ``DIR/summary.csv``.

    ``on_phase`` is called with ``field`` and ``bench`` as each part starts; ``log`` gets
    one-line notes. Progress is what :func:`progress_counts` reads from the folder;
    ``progress`` also shows a bar over the field runs (a console command's).
    """
    from analysis.bench.runner import run_bench
    from analysis.summary import write_summary

    out = config.out_dir
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.json").write_text(json.dumps(config.to_dict(), indent=1))
    units = field_units(config)
    field_dir = out / FIELD_DIR
    stored = done_keys(field_dir)
    on_phase("field")
    n_run = n_skipped = 0
    todo: Iterable[FieldUnit] = units
    if progress:
        from tqdm import tqdm

        todo = tqdm(units, desc="field runs", unit="run")
    for unit in todo:
        if unit.key in stored:
            n_skipped += 1
            continue
        run = run_field_unit(unit, spool_path=field_dir / "spool.sqlite",
                             time_limit_s=config.time_limit_s)
        write_part(field_dir, run.as_row())
        n_run += 1
    field_df = _field_table(config, units)
    bench_df = pd.DataFrame()
    bc = bench_config(config)
    if bc is not None:
        on_phase("bench")
        if config.synthetic:
            log("benchmark: the synthetic scene (generated trials) stands in for ETH/UCY")
        result = run_bench(bc, progress=False, log=log)
        bench_df = result.trials
        write_summary(bench_df, bc.out_dir)
        n_run += result.n_run
        n_skipped += result.n_skipped
    summary = write_matching_summary(field_df, bench_df, out, study_names(config))
    return MatchingResult(config, field_df, bench_df, summary, n_run, n_skipped)


def collect(config: MatchingConfig) -> pd.DataFrame:
    """Consolidate whatever runs are stored (a cancelled or failed job's partial results) and
    write ``DIR/summary.csv``; returns the summary."""
    field_df = _field_table(config, field_units(config))
    bench_df = pd.DataFrame()
    bc = bench_config(config)
    if bc is not None:
        keys = sorted({j.key for j in plan_jobs(bc)[0]} & done_keys(bc.out_dir))
        bench_df = consolidate(bc.out_dir, keys) if keys else pd.DataFrame()
    return write_matching_summary(field_df, bench_df, config.out_dir, study_names(config))


__all__ = [
    "BENCH_DIR", "COMPARISON_COLUMNS", "FIELD_DIR", "FIELD_DRIVE_BARS", "PARTS",
    "SUMMARY_COLUMNS", "SUMMARY_FILE",
    "BenchSource", "FieldRun", "FieldUnit", "MatchingConfig", "MatchingError",
    "MatchingResult", "bench_config", "collect", "field_drive_table", "field_units",
    "field_vs_simulation",
    "load_summary", "progress_counts", "run_field_unit", "run_matching", "study_names",
    "summary_frame", "write_matching_summary",
]
