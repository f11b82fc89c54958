"""Collecting the matching simulation's results: ``DIR/summary.csv`` (one row per part x
planner x scenario) from the field and benchmark tables, reading it back, and the study
report's field-vs-simulation table."""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import pandas as pd

from analysis.matching.config import PARTS, SUMMARY_COLUMNS, SUMMARY_FILE, MatchingConfig
from crowdnav_base.files import write_atomically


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


FIELD_DRIVE_BARS = {"min_dist_m": 0.5, "step_ms": 10.0}
"""Issue 23's field-drive bars: every run at the goal, MinD to the true people >= 0.5 m, the
planner's step (each run's 95th percentile) <= 10 ms."""


def field_drive_table(field_df: pd.DataFrame) -> pd.DataFrame:
    """One row per planner x scenario of :class:`FieldRun` rows: ``runs``, ``at_goal``,
    ``collisions``, ``timeouts``, ``min_dist_m`` (the smallest MinD to the true people over the
    runs), ``median_min_dist_m``, ``median_step_ms`` (median of the runs' mean step),
    ``max_step_p95_ms`` (the largest per-run 95th percentile), ``duration_s`` (median) and
    ``passes`` (:data:`FIELD_DRIVE_BARS`)."""
    rows = []
    for (planner, scenario), g in field_df.groupby(["planner", "scenario"], sort=False):
        mind = g["min_dist_true_people_m"].astype(float)
        p95 = float(g["step_ms_p95"].astype(float).max())
        at_goal = int(g["success"].astype(bool).sum())
        rows.append({
            "planner": planner, "scenario": scenario, "runs": len(g), "at_goal": at_goal,
            "collisions": int(g["collision"].astype(bool).sum()),
            "timeouts": int(g["timeout"].astype(bool).sum()),
            "min_dist_m": float(mind.min()), "median_min_dist_m": float(mind.median()),
            "median_step_ms": float(g["step_ms_mean"].astype(float).median()),
            "max_step_p95_ms": p95,
            "duration_s": float(g["duration_s"].astype(float).median()),
            "passes": bool(at_goal == len(g)
                           and float(mind.min()) >= FIELD_DRIVE_BARS["min_dist_m"]
                           and p95 <= FIELD_DRIVE_BARS["step_ms"]),
        })
    return pd.DataFrame(rows)


def study_names(config: MatchingConfig) -> dict[str, str]:
    """Registered planner -> the study's name for it (the same name: every study planner is
    registered and runs by its name)."""
    from planners.agent.planning import registered_name

    return {registered_name(p): p for p in config.planners}


def write_matching_summary(field_df: pd.DataFrame, bench_df: pd.DataFrame, out: Path,
                           aliases: Mapping[str, str] | None = None) -> pd.DataFrame:
    """Write ``out/summary.csv`` whole or not at all (a temporary file renamed over it): the app
    reads it while the job's worker is still running, and a half-written file is no summary."""
    summary = summary_frame(field_df, bench_df, aliases)
    write_atomically(out / SUMMARY_FILE, lambda tmp: summary.to_csv(tmp, index=False))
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
