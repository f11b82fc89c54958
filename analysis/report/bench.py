"""The benchmark report (``crowdnav report bench DIR --out report.html``).

Reads ``DIR/trials.parquet`` (the runner's per-trial table) and writes one HTML file with:
Tables I and II in the paper's layout, our numbers with the paper's beside them (labelled as
the paper's); the TOST table (edge-mpc against each group method present; the paper's margins);
the MinD ratio of group vs pedestrian methods; per-scenario breakdowns; planner step time with
its stage breakdown (bars, log scale); trajectory figures of chosen trials (the trial is run
again with its stored seed and the group spaces are drawn at a few moments). Every number is
computed from the table; the paper's numbers come from :mod:`analysis.paper`.
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from analysis.bench.store import TRIALS_FILE, read_parts
from analysis.errors import AnalysisError
from analysis.paper import compare_to_paper
from analysis.report.figures import colour, new_figure, to_data_uri
from analysis.report.render import render
from analysis.report.trajectories import rerun_trial, trajectory_figure
from analysis.stats import (
    PAPER_MARGINS,
    equivalence_table,
    group_planners,
    mind_ratio,
    pedestrian_planners,
)
from analysis.summary import METRICS, SCENARIO, SETTING, summary_table
from planners.types import STAGES

REFERENCE = "edge-mpc"
TABLES: tuple[tuple[str, str, str], ...] = (
    ("I", "perfect", "Table I: perfect perception"),
    ("II", "lidar", "Table II: LiDAR perception"),
)
METRIC_LABELS: dict[str, str] = {"SR": "SR", "MinD_m": "MinD (m)", "PL_m": "PL (m)",
                                 "time_s": "time (s)"}


@dataclass(frozen=True)
class BenchReportOptions:
    """Settings of a benchmark report.

    Attributes
    ----------
    seed : seeds the bootstrap CIs.
    n_resamples : bootstrap resamples.
    alpha : TOST level (the paper: 0.05).
    n_trajectories : trials drawn as trajectory figures (0: none).
    dataset_root : ETH/UCY root for the reruns (None: the default).
    """

    seed: int = 0
    n_resamples: int = 9999
    alpha: float = 0.05
    n_trajectories: int = 2
    dataset_root: str | None = None
    all_rows: bool = False
    """Report every finished job in ``DIR/rows`` (runs that added planners one at a time to
    one folder), not only the last run's ``trials.parquet``."""


@dataclass
class BenchReport:
    """What the template gets (see ``templates/reports/bench.html``)."""

    title: str
    source: str
    created: str
    n_trials: int
    planners: list[str]
    summary: pd.DataFrame
    paper_tables: list[dict[str, Any]]
    tost: pd.DataFrame
    tost_conclusions: list[str]
    margins: dict[str, float]
    alpha: float
    ratio: pd.DataFrame
    ratio_conclusion: str
    scenarios: list[dict[str, Any]]
    steptime_figure: str | None
    steptime: pd.DataFrame
    trajectories: list[dict[str, Any]] = field(default_factory=list)
    mind_column: str = METRICS["MinD_m"]


def load_trials(bench_dir: str | Path, *, all_rows: bool = False) -> pd.DataFrame:
    """``bench_dir/trials.parquet`` (``all_rows``: every part in ``bench_dir/rows``);
    :class:`AnalysisError` naming the path if absent/empty."""
    if all_rows:
        df = read_parts(bench_dir)
        if df.empty:
            raise AnalysisError(f"{Path(bench_dir) / 'rows'}: no finished jobs stored there")
        return df
    path = Path(bench_dir) / TRIALS_FILE
    if not path.is_file():
        raise AnalysisError(f"{path}: no such file (run `crowdnav bench --out {bench_dir}`)")
    df = pd.read_parquet(path)
    if df.empty:
        raise AnalysisError(f"{path}: the table has no rows")
    return df


def _paper_tables(summary: pd.DataFrame) -> list[dict[str, Any]]:
    """Per table (I perfect, II LiDAR) present: rows of planner -> ours/paper per mode."""
    comp = compare_to_paper(summary)
    out = []
    for label, perception, title in TABLES:
        part = comp[comp["perception"] == perception]
        if part.empty:
            continue
        modes = [m for m in ("offline", "online") if m in set(part["mode"])]
        rows = []
        for planner in dict.fromkeys(part["planner"]):
            cells = {}
            for mode in modes:
                hit = part[(part["planner"] == planner) & (part["mode"] == mode)]
                cells[mode] = None if hit.empty else hit.iloc[0].to_dict()
            rows.append({"planner": planner, "cells": cells})
        out.append({"label": label, "title": title, "modes": modes, "rows": rows,
                    "metrics": list(METRIC_LABELS)})
    return out


def _conclude_tost(tost: pd.DataFrame, alpha: float) -> list[str]:
    lines = []
    for (mode, perception, other), part in tost.groupby(["mode", "perception", "b"],
                                                         sort=False):
        names = [METRIC_LABELS[m] for m in part["metric"]]
        eq = [m for m, e in zip(names, part["equivalent"], strict=True) if e]
        neq = [m for m, e in zip(names, part["equivalent"], strict=True) if not e]
        n = int(part["n"].max())
        text = (f"{mode}/{perception}, {REFERENCE} vs {other} ({n} paired trials): "
                f"equivalent in {', '.join(eq) or 'no metric'}")
        if neq:
            text += f"; not shown equivalent in {', '.join(neq)}"
        lines.append(text + f" (TOST, alpha = {alpha}).")
    return lines


def _conclude_ratio(ratio: pd.DataFrame) -> str:
    if ratio.empty:
        return ("No group method and pedestrian method ran in the same setting: no MinD "
                "ratio.")
    lo, hi = ratio["more_pct"].min(), ratio["more_pct"].max()
    return (f"Group methods keep {lo:+.0f} % to {hi:+.0f} % MinD relative to pedestrian "
            f"methods over the {len(ratio)} pairs here (the paper: 20-35 % more).")


def _scenario_tables(trials: pd.DataFrame) -> list[dict[str, Any]]:
    cols = {"SR": METRICS["SR"], "MinD_m": METRICS["MinD_m"], "PL_m": METRICS["PL_m"]}
    out = []
    for (mode, perception), part in trials.groupby(["mode", "perception"], sort=False):
        planners = list(dict.fromkeys(part["planner"]))
        g = part.assign(**{c: part[c].astype(float) for c in cols.values()}).groupby(
            [*SCENARIO, "planner"], sort=False)
        means = g[list(cols.values())].mean()
        counts = g.size()
        rows = []
        for scene, task in dict.fromkeys(zip(part["scene"], part["task"], strict=True)):
            vals = {}
            for p in planners:
                key = (scene, task, p)
                vals[p] = None if key not in counts.index else {
                    "n": int(counts[key]), **{m: float(means.loc[key, c])
                                              for m, c in cols.items()}}
            rows.append({"scene": scene, "task": task, "values": vals})
        out.append({"mode": mode, "perception": perception, "planners": planners,
                    "rows": rows})
    return out


def steptime_table(trials: pd.DataFrame) -> pd.DataFrame:
    """Mean planner ms per step per planner x setting: ``total_ms`` and ``<stage>_ms``."""
    cols = {"total_ms": "planner_time_mean_s",
            **{f"{s}_ms": f"{s}_time_mean_s" for s in STAGES}}
    have = {k: c for k, c in cols.items() if c in trials.columns}
    out = trials.groupby(list(SETTING), sort=False)[list(have.values())].mean() * 1000.0
    return out.rename(columns={c: k for k, c in have.items()}).reset_index()


def steptime_figure(table: pd.DataFrame) -> str | None:
    """Grouped horizontal bars (log-scale ms): each planner's total and stage times."""
    if table.empty:
        return None
    parts = ["total", *[s for s in STAGES if f"{s}_ms" in table.columns]]
    labels = [f"{r.planner} ({r.mode}, {r.perception})" for r in table.itertuples()]
    fig, ax = new_figure(7.2, 0.55 + 0.42 * len(table) * 1.6)
    h = 0.8 / len(parts)
    y = np.arange(len(table))
    for i, part in enumerate(parts):
        v = table[f"{part}_ms"].to_numpy(float)
        ok = v > 0
        ax.barh(y[ok] - 0.4 + h * (i + 0.5), v[ok], height=h, color=colour(i),
                label=part, edgecolor="white", lw=0.3)
    ax.set_xscale("log")
    ax.set_yticks(y, labels)
    ax.invert_yaxis()
    ax.set_xlabel("mean planner time per step (ms, log scale)")
    ax.grid(axis="x", which="both", color="0.9", lw=0.5)
    ax.set_axisbelow(True)
    ax.axvline(100.0, color="0.3", ls="--", lw=0.8)
    ax.text(100.0, -0.6, " 100 ms = one 10 Hz step", fontsize=7, color="0.3", va="bottom")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    return to_data_uri(fig, "svg")


def choose_trials(trials: pd.DataFrame, n: int) -> list[pd.DataFrame]:
    """Up to ``n`` trials to draw, each as the rows of every planner on it.

    Offline, perfect perception where present; first the scenarios in order, in each the
    trial where the planners' MinD differ most (the most telling picture).
    """
    if n <= 0:
        return []
    pick = trials
    for col, pref in (("mode", "offline"), ("perception", "perfect")):
        if (pick[col] == pref).any():
            pick = pick[pick[col] == pref]
    key = ["scene", "task", "trial_id"]
    spread = pick.groupby(key, sort=False)[METRICS["MinD_m"]].agg(lambda s: s.max() - s.min())
    chosen = []
    for scene, task in dict.fromkeys(zip(pick["scene"], pick["task"], strict=True)):
        s = spread.loc[(scene, task)]
        trial_id = s.fillna(-1).idxmax()
        chosen.append(pick[(pick["scene"] == scene) & (pick["task"] == task)
                           & (pick["trial_id"] == trial_id)])
        if len(chosen) == n:
            break
    return chosen


def build_bench_report(bench_dir: str | Path, out_path: str | Path,
                       options: BenchReportOptions | None = None) -> Path:
    """Write the benchmark report of ``bench_dir`` to ``out_path``; returns the path."""
    opt = options or BenchReportOptions()
    trials = load_trials(bench_dir, all_rows=opt.all_rows)
    rng = np.random.default_rng(opt.seed)
    summary = summary_table(trials)
    planners = list(dict.fromkeys(trials["planner"]))
    others = [p for p in group_planners(planners) if p != REFERENCE]
    tost = equivalence_table(trials, reference=REFERENCE, others=others, rng=rng,
                             alpha=opt.alpha, n_resamples=opt.n_resamples)
    ratio = mind_ratio(trials, rng=rng, n_resamples=opt.n_resamples)
    st = steptime_table(trials)
    figures = []
    for rows in choose_trials(trials, opt.n_trajectories):
        runs = [rerun_trial(r, dataset_root=opt.dataset_root) for _, r in rows.iterrows()]
        first = rows.iloc[0]
        figures.append({"scene": first["scene"], "task": first["task"],
                        "trial_id": int(first["trial_id"]), "mode": first["mode"],
                        "perception": first["perception"], "uri": trajectory_figure(runs),
                        "planners": [r.planner for r in runs]})
    report = BenchReport(
        title="Simulation benchmark report",
        source=str(Path(bench_dir).resolve() / TRIALS_FILE),
        created=dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        n_trials=len(trials), planners=planners, summary=summary,
        paper_tables=_paper_tables(summary), tost=tost,
        tost_conclusions=_conclude_tost(tost, opt.alpha), margins=dict(PAPER_MARGINS),
        alpha=opt.alpha, ratio=ratio, ratio_conclusion=_conclude_ratio(ratio),
        scenarios=_scenario_tables(trials), steptime_figure=steptime_figure(st),
        steptime=st, trajectories=figures,
    )
    has_groups = bool(group_planners(planners)) and bool(pedestrian_planners(planners))
    return render("bench.html", out_path, r=report, has_ratio_pairs=has_groups,
                  reference=REFERENCE, stages=[s for s in STAGES if f"{s}_ms" in st.columns])
