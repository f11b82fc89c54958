"""The benchmark report (``crowdnav report bench DIR --out report.html``).

Reads ``DIR/trials.parquet`` (the runner's per-trial table) and writes one HTML file with:
Tables I and II in the paper's layout, our numbers with the paper's beside them (labelled as
the paper's); the TOST table (edge-mpc against each group method present; the paper's margins);
the MinD ratio of group vs pedestrian methods; per-scenario breakdowns; planner step time with
its stage breakdown (bars, log scale); trajectory figures of chosen trials (the trial is run
again with its stored seed and the group spaces are drawn at a few moments). Every number is
computed from the table; the paper's numbers come from :mod:`analysis.paper`.

Every table and figure lists planners in the paper's order (:func:`order_planners`): the
paper's methods as its table for that perception lists them, then the learned baseline
(crowdattn-rl), then, below a separator, our variants of the paper's methods (a name
``<method>-<variant>``: ``edge-mpc-pure``, ``ped-nopred-boundary``) and last, alphabetically,
planners the paper does not have. Settings go perfect before LiDAR, offline before online
(:func:`setting_key`). A setting that ran fewer trials than the data holds (:func:`trial_count`)
says so wherever its numbers appear (``n = 604 of 732``); paired comparisons (TOST, MinD ratio)
use only the trials both planners ran (:func:`analysis.stats.paired.paired_values`).
"""

from __future__ import annotations

import datetime as dt
import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from analysis.bench.store import TRIALS_FILE, read_parts
from analysis.errors import AnalysisError
from analysis.paper import compare_to_paper
from analysis.report.bench_layout import (
    METRIC_LABELS,
    MODES,
    TABLES,
    TRIAL,
    BenchReport,
    order_planners,
    planner_place,
    scenario_key,
    setting_key,
    sort_rows,
)
from analysis.report.bench_tables import write_tables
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
def trial_count(trials: pd.DataFrame) -> int:
    """How many distinct trials (scene, task, trial id) the table holds over all settings:
    the count a complete setting has."""
    return len(trials[list(TRIAL)].drop_duplicates())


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
    tables: str | None = None
    """A folder for the report's tables as CSV and Markdown
    (:func:`analysis.report.bench_tables.write_tables`); None: the HTML only."""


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


def _modes(present: Iterable[str]) -> list[str]:
    have = set(present)
    return [m for m in MODES if m in have] + sorted(have - set(MODES))


def _paper_tables(summary: pd.DataFrame, full: int) -> list[dict[str, Any]]:
    """Per table (I perfect, II LiDAR) present: rows of planner -> ours/paper per mode, in
    report order (``heading`` on a row that starts a section below the paper's rows); a
    cell's ``incomplete`` says its setting ran fewer than ``full`` trials."""
    comp = compare_to_paper(summary)
    out = []
    for label, perception, title in TABLES:
        part = comp[comp["perception"] == perception]
        if part.empty:
            continue
        modes = _modes(part["mode"])
        names = pd.DataFrame({"planner": list(dict.fromkeys(part["planner"])), "mode": "",
                              "perception": perception})
        rows = []
        for r in sort_rows(names).itertuples():
            cells = {}
            for mode in modes:
                hit = part[(part["planner"] == r.planner) & (part["mode"] == mode)]
                cells[mode] = None if hit.empty else {
                    **hit.iloc[0].to_dict(),
                    "incomplete": int(hit.iloc[0]["n_trials"]) < full}
            rows.append({"planner": r.planner, "label": planner_place(r.planner, perception)
                         .label, "extra": r.extra, "heading": r.heading, "cells": cells})
        out.append({"label": label, "title": title, "modes": modes, "rows": rows,
                    "metrics": list(METRIC_LABELS),
                    "incomplete": any(c and c["incomplete"] for row in rows
                                      for c in row["cells"].values())})
    return out


def incomplete_settings(summary: pd.DataFrame, full: int) -> list[str]:
    """``"group-conv offline/perfect: n = 604 of 732 trials"`` for each setting of
    ``summary`` (:func:`analysis.summary.summary_table`) with fewer than ``full`` trials."""
    part = sort_rows(summary[summary["n_trials"] < full])
    return [f"{r.planner} {r.mode}/{r.perception}: n = {int(r.n_trials)} of {full} trials"
            for r in part.itertuples()]


def _conclude_tost(tost: pd.DataFrame, alpha: float, full: int) -> list[str]:
    lines = []
    for (mode, perception, other), part in tost.groupby(["mode", "perception", "b"],
                                                         sort=False):
        names = [METRIC_LABELS[m] for m in part["metric"]]
        eq = [m for m, e in zip(names, part["equivalent"], strict=True) if e]
        neq = [m for m, e in zip(names, part["equivalent"], strict=True) if not e]
        n = int(part["n"].max())
        pairs = f"{n} paired trials" + (f", the ones both ran, of {full}" if n < full else "")
        text = (f"{mode}/{perception}, {REFERENCE} vs {other} ({pairs}): "
                f"equivalent in {', '.join(eq) or 'no metric'}")
        if neq:
            text += f"; not shown equivalent in {', '.join(neq)}"
        lines.append(text + f" (TOST, alpha = {alpha}).")
    return lines


def _conclude_ratio(ratio: pd.DataFrame) -> str:
    if ratio.empty:
        return ("No group method and pedestrian method ran in the same setting: no MinD "
                "ratio.")
    paper = ratio[~ratio["extra"]] if "extra" in ratio else ratio
    if paper.empty:
        return "Only variants ran: no MinD ratio of the paper's methods."
    lo, hi = paper["more_pct"].min(), paper["more_pct"].max()
    return (f"Group methods keep {lo:+.0f} % to {hi:+.0f} % MinD relative to pedestrian "
            f"methods over the {len(paper)} pairs of the paper's methods here (the paper: "
            "20-35 % more).")


def _scenario_tables(trials: pd.DataFrame) -> list[dict[str, Any]]:
    """Per setting: per scenario and planner (report order) n, SR, MinD, PL; ``full`` is
    the scenario's trial count in the data (a cell with fewer says so)."""
    cols = {"SR": METRICS["SR"], "MinD_m": METRICS["MinD_m"], "PL_m": METRICS["PL_m"]}
    full = trials[list(TRIAL)].drop_duplicates().groupby(list(SCENARIO), sort=False).size()
    out = []
    groups = dict(list(trials.groupby(["mode", "perception"], sort=False)))
    for mode, perception in sorted(groups, key=lambda k: setting_key(*k)):
        part = groups[(mode, perception)]
        planners = order_planners(part["planner"], perception)
        g = part.assign(**{c: part[c].astype(float) for c in cols.values()}).groupby(
            [*SCENARIO, "planner"], sort=False)
        means = g[list(cols.values())].mean()
        counts = g.size()
        rows = []
        scenarios = dict.fromkeys(zip(part["scene"], part["task"], strict=True))
        for scene, task in sorted(scenarios, key=lambda k: scenario_key(*k)):
            vals = {}
            for p in planners:
                key = (scene, task, p)
                vals[p] = None if key not in counts.index else {
                    "n": int(counts[key]), **{m: float(means.loc[key, c])
                                              for m, c in cols.items()}}
            rows.append({"scene": scene, "task": task, "full": int(full[(scene, task)]),
                         "values": vals})
        out.append({"mode": mode, "perception": perception, "planners": planners,
                    "places": {p: planner_place(p, perception) for p in planners},
                    "rows": rows})
    return out


def steptime_table(trials: pd.DataFrame) -> pd.DataFrame:
    """Mean planner ms per step per planner x setting (report order): ``n`` (trials),
    ``total_ms`` and ``<stage>_ms``."""
    cols = {"total_ms": "planner_time_mean_s",
            **{f"{s}_ms": f"{s}_time_mean_s" for s in STAGES}}
    have = {k: c for k, c in cols.items() if c in trials.columns}
    g = trials.groupby(list(SETTING), sort=False)
    out = (g[list(have.values())].mean() * 1000.0).rename(
        columns={c: k for k, c in have.items()})
    out.insert(0, "n", g.size())
    return sort_rows(out.reset_index())


def steptime_axes(table: pd.DataFrame) -> tuple[Any, Any] | None:
    """The figure of :func:`steptime_figure` as ``(fig, ax)`` (``None`` for an empty table).

    Grouped horizontal bars (log-scale ms): each planner's total and stage times, rows in
    ``table``'s order, a line between settings. With every planner of Tables I and II the
    figure runs to ~30 rows, so the legend (titled with the unit) and the x tick labels sit
    at its top (where a reader starts), the tick labels again at the bottom, and the 100 ms
    line's label inside the axes beside the line."""
    if table.empty:
        return None
    parts = ["total", *[s for s in STAGES if f"{s}_ms" in table.columns]]
    labels = [f"{r.planner} ({r.mode}, {r.perception})" for r in table.itertuples()]
    fig, ax = new_figure(7.2, 1.4 + 0.42 * len(table) * 1.6, layout="constrained")
    h = 0.8 / len(parts)
    y = np.arange(len(table))
    for i, part in enumerate(parts):
        v = table[f"{part}_ms"].to_numpy(float)
        ok = v > 0
        ax.barh(y[ok] - 0.4 + h * (i + 0.5), v[ok], height=h, color=colour(i),
                label=part, edgecolor="white", lw=0.3)
    ax.set_xscale("log")
    ax.set_yticks(y, labels)
    if "extra" in table:  # variants and planners not in the paper: grey italic labels
        for tick, extra in zip(ax.get_yticklabels(), table["extra"], strict=True):
            if extra:
                tick.set(style="italic", color="0.35")
    settings = list(zip(table["mode"], table["perception"], strict=True))
    for i in range(1, len(settings)):
        if settings[i] != settings[i - 1]:  # a line between settings
            ax.axhline(i - 0.5, color="0.6", lw=0.6)
    ax.set_ylim(len(table) - 0.5, -0.5)  # first row on top, no empty margin
    ax.set_xlabel("mean planner time per step (ms, log scale)")
    ax.tick_params(axis="x", which="both", top=True, labeltop=True)
    ax.grid(axis="x", which="both", color="0.9", lw=0.5)
    ax.set_axisbelow(True)
    ax.axvline(100.0, color="0.3", ls="--", lw=0.8)
    # the line's label just inside the top of the axes, left of the line (blended transform:
    # x in data, y in axes units)
    ax.text(100.0, 0.998, "100 ms = one 10 Hz step ", transform=ax.get_xaxis_transform(),
            fontsize=7, color="0.3", ha="right", va="top")
    # the unit at the top too, where a reader of a tall figure starts (the axis label is at
    # the bottom)
    fig.legend(loc="outside upper center", ncol=len(parts), fontsize=8, frameon=False,
               title="mean planner time per step, ms (log scale)", title_fontsize=8)
    return fig, ax


def steptime_figure(table: pd.DataFrame) -> str | None:
    """:func:`steptime_axes` as an SVG ``data:`` URI (``None`` for an empty table)."""
    drawn = steptime_axes(table)
    return None if drawn is None else to_data_uri(drawn[0], "svg")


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
    # grouped sorted, so that a scenario's rows come by .loc without pandas' lexsort warning
    spread = pick.groupby(key)[METRICS["MinD_m"]].agg(lambda s: s.max() - s.min())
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
    full = trial_count(trials)
    planners = order_planners(trials["planner"])
    others = [p for p in group_planners(planners) if p != REFERENCE]
    tost = sort_rows(equivalence_table(trials, reference=REFERENCE, others=others, rng=rng,
                                       alpha=opt.alpha, n_resamples=opt.n_resamples), ("b",))
    ratio = sort_rows(mind_ratio(trials, rng=rng, n_resamples=opt.n_resamples),
                      ("group", "ped"))
    st = steptime_table(trials)
    figures = []
    for rows in choose_trials(trials, opt.n_trajectories):
        first = rows.iloc[0]
        order = order_planners(rows["planner"], first["perception"])
        rows = rows.set_index("planner", drop=False).loc[order]
        runs = [rerun_trial(r, dataset_root=opt.dataset_root) for _, r in rows.iterrows()]
        figures.append({"scene": first["scene"], "task": first["task"],
                        "trial_id": int(first["trial_id"]), "mode": first["mode"],
                        "perception": first["perception"], "uri": trajectory_figure(runs),
                        "planners": [r.planner for r in runs]})
    # relative to the working directory: a report (or its screenshot) names no machine path
    source = Path(os.path.relpath(Path(bench_dir).resolve()
                                  / ("rows" if opt.all_rows else TRIALS_FILE)))
    report = BenchReport(
        title="Simulation benchmark report", source=str(source),
        created=dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        n_trials=len(trials), planners=planners, summary=summary, full_trials=full,
        incomplete=incomplete_settings(summary, full),
        paper_tables=_paper_tables(summary, full), tost=tost,
        tost_conclusions=_conclude_tost(tost, opt.alpha, full), margins=dict(PAPER_MARGINS),
        alpha=opt.alpha, ratio=ratio, ratio_conclusion=_conclude_ratio(ratio),
        scenarios=_scenario_tables(trials), steptime_figure=steptime_figure(st),
        steptime=st, trajectories=figures,
    )
    has_groups = bool(group_planners(planners)) and bool(pedestrian_planners(planners))
    if opt.tables is not None:
        write_tables(report, opt.tables)
    return render("bench.html", out_path, r=report, has_ratio_pairs=has_groups,
                  reference=REFERENCE, stages=[s for s in STAGES if f"{s}_ms" in st.columns])
