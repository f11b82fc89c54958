"""The matching simulation of a field study: its own protocol, in simulation.

For a study's planners (its conditions) :func:`run_matching` runs two parts into one folder:

- **field** (``DIR/field/``): every planner in the ``sim`` field scene
  (:mod:`planners.agent.backends.sim`), for each of the study's scenarios the simulator knows
  (``cross``, ``flow``), each rotation of the groups over the starting positions (rotation
  ``r`` puts group ``g`` at position ``(g + r) % 3``, as the run sheet rotates them), over
  ``seeds`` seeds. A run goes through the field robot's own agent code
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

Both parts skip what is already stored, so a rerun into the same folder resumes.
``DIR/summary.csv`` (:func:`summary_frame`) has one row per part x planner x scenario:
``n``, ``SR`` (share reaching the goal), ``collisions``, ``timeouts`` (counts), ``MinD_m``,
``PL_m``, ``duration_s`` (means over the runs), ``step_ms`` (mean planner step time). Plain
means over runs (the benchmark's own ``summary.csv`` keeps the paper's mean of scene means).

A study planner that is not registered runs as its stand-in
(:data:`planners.agent.planning.STAND_INS`); ``runs_as`` says which planner ran.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pandas as pd

from analysis.bench.config import BenchConfig
from analysis.bench.jobs import Job, job_seed, plan_jobs
from analysis.bench.store import consolidate, done_keys, write_part
from analysis.errors import AnalysisError

__all__ = [
    "BENCH_DIR", "COMPARISON_COLUMNS", "FIELD_DIR", "PARTS", "SUMMARY_COLUMNS", "SUMMARY_FILE",
    "BenchSource", "FieldRun", "FieldUnit", "MatchingConfig", "MatchingError",
    "MatchingResult", "bench_config", "collect", "field_units", "field_vs_simulation",
    "load_summary", "progress_counts", "run_field_unit", "run_matching", "study_names",
    "summary_frame", "write_matching_summary",
]

FIELD_DIR = "field"
BENCH_DIR = "bench"
SUMMARY_FILE = "summary.csv"
PARTS: tuple[str, ...] = ("field simulation", "benchmark")
"""The ``part`` column of the summary: the sim field scene, and the ETH/UCY benchmark."""
FIELD_SCENARIOS: tuple[str, ...] = ("cross", "flow")
SUMMARY_COLUMNS: tuple[str, ...] = (
    "part", "planner", "runs_as", "scenario", "n", "SR", "collisions", "timeouts", "MinD_m",
    "PL_m", "duration_s", "step_ms",
)
BenchSource = Literal["auto", "synthetic"]
_LOCAL_URL = "http://127.0.0.1/simulated"  # batches stay in the local spool (no sender)


class MatchingError(AnalysisError, ValueError):
    """A matching simulation that cannot run (no planner, no known scenario, bad counts)."""


@dataclass(frozen=True)
class MatchingConfig:
    """One matching simulation.

    Attributes
    ----------
    planners : the study's planner names (conditions), stand-ins allowed.
    scenarios : the study's scenarios; those the sim field scene has (``cross``, ``flow``) run.
    seeds : seeds per planner x scenario x starting-position rotation (1..50).
    bench_per_scenario : benchmark trials per scene x task (0: no benchmark part; <= 50).
    out : the job's folder.
    base_seed : every seed derives from it.
    time_limit_s : a field run's time limit (the study app's 60 s).
    bench_source : ``auto`` (ETH/UCY when the data is present, else synthetic) or
        ``synthetic``.
    dataset_root : ETH/UCY root (None: :func:`planners.paths.dataset_root`).
    """

    planners: tuple[str, ...]
    scenarios: tuple[str, ...]
    out: str
    seeds: int = 5
    bench_per_scenario: int = 1
    base_seed: int = 0
    time_limit_s: float = 60.0
    bench_source: BenchSource = "auto"
    dataset_root: str | None = None
    field_scenarios: tuple[str, ...] = field(init=False)

    def __post_init__(self) -> None:
        from planners.agent.planning import registered_name
        from planners.errors import RequestFieldError

        object.__setattr__(self, "planners", tuple(self.planners))
        object.__setattr__(self, "scenarios", tuple(self.scenarios))
        if not self.planners:
            raise MatchingError("planners: the study names no planner")
        for name in self.planners:
            try:
                registered_name(name)
            except RequestFieldError as exc:
                raise MatchingError(f"planners: {exc}") from None
        known = tuple(s for s in self.scenarios if s.lower() in FIELD_SCENARIOS)
        if not known:
            raise MatchingError(f"scenarios: none of {', '.join(self.scenarios)} is a sim "
                                f"field scenario ({', '.join(FIELD_SCENARIOS)})")
        object.__setattr__(self, "field_scenarios", tuple(s.lower() for s in known))
        if not 1 <= self.seeds <= 50:
            raise MatchingError(f"seeds: must be 1..50, got {self.seeds}")
        if not 0 <= self.bench_per_scenario <= 50:
            raise MatchingError(f"bench_per_scenario: must be 0..50, got "
                                f"{self.bench_per_scenario}")
        if not (math.isfinite(self.time_limit_s) and self.time_limit_s > 0):
            raise MatchingError(f"time_limit_s: must be > 0, got {self.time_limit_s}")
        if self.bench_source not in ("auto", "synthetic"):
            raise MatchingError(f"bench_source: auto or synthetic, got {self.bench_source!r}")

    @property
    def out_dir(self) -> Path:
        return Path(self.out)

    @property
    def synthetic(self) -> bool:
        """Whether the benchmark part runs on the built-in synthetic scene (asked for, or the
        ETH/UCY data or the G-MPC trial list is absent)."""
        from planners.paths import benchmarks_root, dataset_root

        if self.bench_source == "synthetic":
            return True
        root = dataset_root(self.dataset_root)
        return root is None or not root.is_dir() or benchmarks_root() is None

    def to_dict(self) -> dict[str, Any]:
        """The resolved configuration (JSON-ready), stored with the results."""
        d = asdict(self)
        d["synthetic"] = self.synthetic
        return d


# --------------------------------------------------------------------------- field part
@dataclass(frozen=True)
class FieldUnit:
    """One simulated field run: planner, scenario, rotation of the groups, seed index."""

    planner: str
    scenario: str
    rotation: int
    seed_index: int
    seed: int
    positions: tuple[int, ...]

    @property
    def key(self) -> str:
        text = json.dumps([self.planner, self.scenario, list(self.positions), self.seed])
        return "field-" + hashlib.sha256(text.encode()).hexdigest()[:20]


@dataclass(frozen=True)
class FieldRun:
    """The record of one simulated field run (one row of ``field/trials.parquet``).

    ``outcome`` is the agent's end state (``goal``, ``collision``, ``timeout``, ``failed``);
    distances in metres, times in seconds, ``step_ms_*`` in milliseconds;
    ``min_dist_true_people_m`` is to the simulator's people (ground truth, as the benchmark's
    MinD), ``min_dist_tracked_people_m`` to the people the planner was given (NaN when no
    person was tracked).
    """

    job_key: str
    planner: str
    runs_as: str
    scenario: str
    rotation: int
    positions: str
    seed_index: int
    seed: int
    outcome: str
    success: bool
    collision: bool
    timeout: bool
    error: str
    n_samples: int
    duration_s: float
    path_length_m: float
    min_dist_true_people_m: float
    min_dist_tracked_people_m: float
    step_ms_mean: float
    step_ms_p95: float
    time_limit_s: float

    def as_row(self) -> dict[str, Any]:
        return asdict(self)


def field_units(config: MatchingConfig) -> list[FieldUnit]:
    """Every field run of ``config``, planner by planner (the seed does not depend on the
    planner: each sees the same people)."""
    from planners.agent.field import FIELD

    units = []
    for planner in config.planners:
        for scenario in config.field_scenarios:
            n = len(FIELD.starts(scenario))
            for r in range(n):
                positions = tuple((g + r) % n for g in range(n))
                for s in range(config.seeds):
                    seed = job_seed(config.base_seed, f"field-{scenario}", r * 1000 + s)
                    units.append(FieldUnit(planner, scenario, r, s, seed, positions))
    return units


def _nan(v: float | None) -> float:
    return math.nan if v is None else float(v)


def run_field_unit(unit: FieldUnit, *, spool_path: Path, time_limit_s: float) -> FieldRun:
    """Run one simulated field run through the agent's own code and summarise it."""
    from analysis.path_metrics import path_metrics
    from planners.agent.app import RunRequest, start_run_from_request
    from planners.agent.backends.sim import SimBackend
    from planners.agent.runner import Agent
    from planners.agent.settings import AgentSettings
    from planners.agent.spool import TelemetrySpool

    # no heartbeat watchdog and no step deadline (the sim steps as fast as the planner
    # allows, whatever the machine's load), one telemetry batch per run
    # (the other settings: the agent's defaults and its CROWDNAV_AGENT_* environment)
    settings = AgentSettings.model_validate(dict(
        token="simulation", spool_path=spool_path, realtime=False, heartbeat_timeout_s=1e9,
        step_deadline_ms=1e9, telemetry_batch_s=1e6))
    spool = TelemetrySpool(spool_path)
    agent = Agent(settings, SimBackend(), spool=spool)
    try:
        run_id = start_run_from_request(agent, RunRequest(
            planner=unit.planner, scenario=unit.scenario,  # type: ignore[arg-type]
            start_positions=list(unit.positions), seed=unit.seed, time_limit_s=time_limit_s,
            telemetry_url=_LOCAL_URL))
        agent.wait()
        status = agent.run_status(run_id)
        samples = [s for b in spool.batches(run_id) for s in json.loads(b.body)["samples"]]
        spool.delete_through(run_id, 1 << 62)
    finally:
        agent.shutdown()
        spool.close()
    t = np.array([s["t_s"] for s in samples], float)
    xy = np.array([s["pose"][:2] for s in samples], float).reshape(-1, 2)
    step = np.array([np.nan if s["step_ms"] is None else s["step_ms"] for s in samples], float)
    m = path_metrics(t_s=t, xy_m=xy, people=[s["people"] for s in samples], step_ms=step,
                     people_truth=[s.get("people_truth") for s in samples])
    state = str(status["state"])
    return FieldRun(
        job_key=unit.key, planner=unit.planner,
        runs_as=str(status.get("planner_stand_in") or unit.planner), scenario=unit.scenario,
        rotation=unit.rotation, positions=",".join(map(str, unit.positions)),
        seed_index=unit.seed_index, seed=unit.seed, outcome=state, success=state == "goal",
        collision=state == "collision", timeout=state == "timeout",
        error=str(status.get("error") or ""), n_samples=len(samples),
        duration_s=_nan(m["duration_s"]), path_length_m=_nan(m["path_length_m"]),
        min_dist_true_people_m=_nan(m["min_dist_true_people_m"]),
        min_dist_tracked_people_m=_nan(m["min_dist_tracked_people_m"]),
        step_ms_mean=_nan(m["step_ms_mean"]),
        step_ms_p95=_nan(m["step_ms_p95"]), time_limit_s=float(time_limit_s),
    )


# --------------------------------------------------------------------------- benchmark part
def bench_config(config: MatchingConfig) -> BenchConfig | None:
    """The benchmark grid of ``config`` (None when ``bench_per_scenario`` is 0 or no planner
    runs with perfect perception): offline, perfect perception, registered names."""
    from planners.agent.planning import registered_name
    from planners.registry import get_spec

    if config.bench_per_scenario == 0:
        return None
    names = tuple(dict.fromkeys(registered_name(p)[0] for p in config.planners))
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
) -> MatchingResult:
    """Run (or resume) both parts of ``config`` and write ``DIR/summary.csv``.

    ``on_phase`` is called with ``field`` and ``bench`` as each part starts; ``log`` gets
    one-line notes. Progress is what :func:`progress_counts` reads from the folder.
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
    for unit in units:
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


# --------------------------------------------------------------------------- summary
def _rows(df: pd.DataFrame, part: str, scenario_col: str, cols: dict[str, str],
          runs_as: str) -> Iterator[dict[str, Any]]:
    for (planner, scenario), g in df.groupby(["planner", scenario_col], sort=False):
        yield {
            "part": part, "planner": planner,
            "runs_as": str(g[runs_as].iloc[0]) if runs_as in g else planner,
            "scenario": scenario, "n": len(g),
            "SR": float(g["success"].astype(float).mean()),
            "collisions": int(g["collision"].astype(bool).sum()),
            "timeouts": int(g["timeout"].astype(bool).sum()),
            "MinD_m": float(g[cols["MinD_m"]].astype(float).mean()),
            "PL_m": float(g[cols["PL_m"]].astype(float).mean()),
            "duration_s": float(g[cols["duration_s"]].astype(float).mean()),
            "step_ms": float(g[cols["step_ms"]].astype(float).mean() * cols.get("_ms", 1.0)),
        }


_FIELD_COLS = {"MinD_m": "min_dist_true_people_m", "PL_m": "path_length_m",
               "duration_s": "duration_s", "step_ms": "step_ms_mean"}
_BENCH_COLS: dict[str, Any] = {"MinD_m": "min_ped_dist_all_m", "PL_m": "path_length_m",
                               "duration_s": "nav_time_s", "step_ms": "planner_time_mean_s",
                               "_ms": 1e3}


def summary_frame(field_df: pd.DataFrame, bench_df: pd.DataFrame,
                  aliases: Mapping[str, str] | None = None) -> pd.DataFrame:
    """One row per part x planner x scenario (columns :data:`SUMMARY_COLUMNS`, see the module
    docstring). ``field_df``: :class:`FieldRun` rows; ``bench_df``: benchmark rows (the
    benchmark's ``task`` is the scenario; its planner, the registered one, is ``runs_as``
    and ``aliases`` maps it back to the study's name)."""
    rows: list[dict[str, Any]] = []
    if not field_df.empty:
        rows.extend(_rows(field_df, PARTS[0], "scenario", _FIELD_COLS, "runs_as"))
    if not bench_df.empty:
        for r in _rows(bench_df, PARTS[1], "task", _BENCH_COLS, "planner"):
            rows.append(r | {"planner": (aliases or {}).get(r["runs_as"], r["runs_as"])})
    return pd.DataFrame(rows, columns=list(SUMMARY_COLUMNS))


def study_names(config: MatchingConfig) -> dict[str, str]:
    """Registered planner -> the study's name for it (a stand-in -> the planner it stands
    in for)."""
    from planners.agent.planning import registered_name

    return {registered_name(p)[0]: p for p in config.planners}


def write_matching_summary(field_df: pd.DataFrame, bench_df: pd.DataFrame, out: Path,
                           aliases: Mapping[str, str] | None = None) -> pd.DataFrame:
    summary = summary_frame(field_df, bench_df, aliases)
    summary.to_csv(out / SUMMARY_FILE, index=False)
    return summary


def load_summary(out: str | Path) -> pd.DataFrame:
    """``DIR/summary.csv`` of a job folder (an empty frame with the columns when absent)."""
    path = Path(out) / SUMMARY_FILE
    if not path.is_file():
        return pd.DataFrame(columns=list(SUMMARY_COLUMNS))
    return pd.read_csv(path)


# --------------------------------------------------------------------------- report
COMPARISON_COLUMNS: tuple[str, ...] = (
    "planner", "scenario", "field_trials", "field_reached", "field_collisions", "field_runs",
    "field_duration_s", "field_PL_m", "field_MinD_m", "field_MinD_tracked_m", "sim_runs_as",
    "sim_n", "sim_SR",
    "sim_collisions", "sim_MinD_m", "sim_PL_m", "sim_duration_s", "sim_step_ms",
)


def field_vs_simulation(trials: pd.DataFrame, run_summary: pd.DataFrame,
                        summary: pd.DataFrame) -> pd.DataFrame:
    """Per study planner x scenario: the field trials next to the simulated field scene.

    Parameters
    ----------
    trials : the study's trials (``scenario``, ``condition``, ``outcome``; a trial without an
        outcome is not counted).
    run_summary : per ``scenario, condition`` the medians of the robot-run metrics
        (``n``, ``duration_s``, ``path_length_m``, ``min_dist_true_people_m`` (ground
        truth: a simulated robot only), ``min_dist_tracked_people_m``), possibly empty.
    summary : a job's :func:`summary_frame`; its ``field simulation`` rows are used.

    Returns
    -------
    DataFrame with :data:`COMPARISON_COLUMNS`: field trial counts (with an outcome,
    ``reached_goal``, ``collision``), the field runs' medians, and the simulation's ``sim_*``
    values (means, as in the summary); NaN where one side has no data. One row per
    (planner, scenario) of either side, field order first.
    """
    rows: dict[tuple[str, str], dict[str, Any]] = {}

    def row(planner: str, scenario: str) -> dict[str, Any]:
        return rows.setdefault((planner, scenario.lower()), {
            c: math.nan for c in COMPARISON_COLUMNS} | {"planner": planner,
                                                        "scenario": scenario.lower()})

    marked = trials[trials["outcome"].notna()] if not trials.empty else trials
    for (planner, scenario), g in (marked.groupby(["condition", "scenario"], sort=False)
                                   if not marked.empty else []):
        r = row(str(planner), str(scenario))
        r["field_trials"] = len(g)
        r["field_reached"] = int((g["outcome"] == "reached_goal").sum())
        r["field_collisions"] = int((g["outcome"] == "collision").sum())
    for m in run_summary.itertuples() if not run_summary.empty else []:
        r = row(str(m.condition), str(m.scenario))
        r["field_runs"] = int(m.n)
        r["field_duration_s"] = float(m.duration_s)
        r["field_PL_m"] = float(m.path_length_m)
        r["field_MinD_m"] = float(m.min_dist_true_people_m)
        r["field_MinD_tracked_m"] = float(m.min_dist_tracked_people_m)
    sim = summary[summary["part"] == PARTS[0]] if not summary.empty else summary
    for s in sim.itertuples():
        r = row(str(s.planner), str(s.scenario))
        r.update(sim_runs_as=s.runs_as, sim_n=int(s.n), sim_SR=float(s.SR),
                 sim_collisions=int(s.collisions), sim_MinD_m=float(s.MinD_m),
                 sim_PL_m=float(s.PL_m), sim_duration_s=float(s.duration_s),
                 sim_step_ms=float(s.step_ms))
    return pd.DataFrame(list(rows.values()), columns=list(COMPARISON_COLUMNS))
