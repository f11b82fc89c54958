"""The benchmark report's tables as files (``crowdnav report bench DIR --tables TABLES``).

The HTML report is for reading; a paper, a doc or another analysis wants the same numbers as
data. :func:`write_tables` writes, from the very :class:`~analysis.report.bench_layout.BenchReport`
the HTML is rendered from (so the two cannot disagree):

- ``paper_tables.csv``: one row per planner x mode x perception, ours and the paper's SR,
  MinD (m), PL (m) and time (s per step) with their differences, the trial count and the
  collisions and time-outs (:func:`analysis.paper.compare_to_paper` of the summary);
- ``tost.csv``, ``mind_ratio.csv``, ``steptime.csv``: the report's TOST, MinD-ratio and
  step-time tables as they are (columns of :data:`analysis.stats.TOST_COLUMNS` and
  :data:`analysis.stats.RATIO_COLUMNS`; step-time stages in ms);
- ``tables.md``: Tables I and II with the paper's numbers in brackets, the TOST table, the
  MinD ratios and the report's conclusions, in Markdown.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pandas as pd

from analysis.paper import compare_to_paper
from analysis.report.bench_layout import (
    MODES,
    SECTION_HEADINGS,
    TABLES,
    BenchReport,
    planner_place,
    section_of,
    sort_rows,
)
from analysis.report.render import num, pvalue, seconds

FILES: tuple[str, ...] = ("paper_tables.csv", "tost.csv", "mind_ratio.csv", "steptime.csv",
                          "tables.md")


def paper_rows(report: BenchReport) -> pd.DataFrame:
    """Ours beside the paper per planner x mode x perception, in the report's order, with
    the collisions and time-outs of each setting."""
    comp = compare_to_paper(report.summary)
    counts = report.summary[["planner", "mode", "perception", "collisions", "timeouts"]]
    return sort_rows(comp.merge(counts, on=["planner", "mode", "perception"], how="left"))


def _ours(r: Any, full: int) -> str:
    n = "" if int(r.n_trials) >= full else f"n = {int(r.n_trials)} of {full}; "
    return (f"{num(r.SR_ours)} / {num(r.MinD_m_ours)} / {num(r.PL_m_ours, 2)} / "
            f"{seconds(r.time_s_ours)} s ({n}{int(r.collisions)} coll, {int(r.timeouts)} t/o)")


def _paper(r: Any) -> str:
    if not bool(r.in_paper):
        return ""
    return (f" [paper {num(r.SR_paper)} / {num(r.MinD_m_paper)} / {num(r.PL_m_paper, 2)} / "
            f"{seconds(r.time_s_paper)} s]")


def markdown(report: BenchReport, rows: pd.DataFrame) -> str:
    """The Markdown of :func:`write_tables` (``rows``: :func:`paper_rows`)."""
    full = report.full_trials
    out = [f"# {report.title}", "",
           f"{report.n_trials} trial runs of {full} distinct trials, from `{report.source}`, "
           f"{report.created}. SR / MinD m / PL m / planner time per step, means over the "
           f"scenarios; MinD is `{report.mind_column}`; the paper's numbers in brackets.", ""]
    for _label, perception, title in TABLES:
        part = rows[rows["perception"] == perception]
        if part.empty:
            continue
        modes = [m for m in MODES if (part["mode"] == m).any()]
        out += [f"## {title}", "", "| planner | " + " | ".join(modes) + " |",
                "|---|" + "---|" * len(modes)]
        section = 0
        for planner in dict.fromkeys(part["planner"]):
            place = planner_place(planner, perception)
            if section_of([place]) > section:  # a section below the paper's methods begins
                section = section_of([place])
                heading = SECTION_HEADINGS[("", "variant", "other")[section]]
                out.append(f"| *{heading}* |" + " |" * len(modes))
            cells = []
            for mode in modes:
                hit = part[(part["planner"] == planner) & (part["mode"] == mode)]
                cells.append("-" if hit.empty else
                             _ours(hit.iloc[0], full) + _paper(hit.iloc[0]))
            name = planner + (f": {place.label}" if place.extra else "")
            out.append(f"| {name} | " + " | ".join(cells) + " |")
        out.append("")
    if report.incomplete:
        out += ["Incomplete settings: " + "; ".join(report.incomplete) + ".", ""]
    if not report.tost.empty:
        out += ["## TOST: edge-mpc against each group method", "",
                "Paired per trial; mean difference edge-mpc minus the other with its 95 % "
                "bootstrap CI; margins " + ", ".join(f"{k} +-{v:g}" for k, v in
                                                      report.margins.items()) + ".", "",
                "| mode | perception | pair | metric | n | mean diff [95 % CI] | p (TOST) "
                "| equivalent |", "|---|---|---|---|---|---|---|---|"]
        for t in report.tost.itertuples():
            out.append(f"| {t.mode} | {t.perception} | {t.a} vs {t.b} | {t.metric} | {t.n} | "
                       f"{t.mean_diff:+.3f} [{t.ci_low:+.3f}, {t.ci_high:+.3f}] | "
                       f"{pvalue(t.p_tost)} | {'yes' if t.equivalent else 'no'} |")
        out += [""] + [f"- {line}" for line in report.tost_conclusions] + [""]
    if not report.ratio.empty:
        out += ["## MinD ratio: group vs pedestrian methods", "",
                "| mode | perception | group | pedestrian | n | MinD group m | MinD ped m "
                "| ratio [95 % CI] | more |", "|---|---|---|---|---|---|---|---|---|"]
        for r in report.ratio.itertuples():
            out.append(f"| {r.mode} | {r.perception} | {r.group} | {r.ped} | {r.n} | "
                       f"{num(r.mind_group_m)} | {num(r.mind_ped_m)} | {num(r.ratio)} "
                       f"[{num(r.ci_low)}, {num(r.ci_high)}] | {r.more_pct:+.0f} % |")
        out.append("")
    out += [report.ratio_conclusion, ""]
    return "\n".join(out)


def write_tables(report: BenchReport, dest: str | Path) -> list[Path]:
    """Write :data:`FILES` into ``dest`` (created); returns their paths."""
    folder = Path(dest)
    folder.mkdir(parents=True, exist_ok=True)
    rows = paper_rows(report)
    frames = {"paper_tables.csv": rows.drop(columns=["heading"], errors="ignore"),
              "tost.csv": report.tost,
              "mind_ratio.csv": report.ratio, "steptime.csv": report.steptime}
    paths = []
    for name, frame in frames.items():
        frame.to_csv(folder / name, index=False)
        paths.append(folder / name)
    md = folder / "tables.md"
    md.write_text(markdown(report, rows), encoding="utf-8")
    return [*paths, md]
