"""The benchmark report from a small real benchmark run: its numbers equal summary.csv."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

import pandas as pd
import pytest

from analysis.errors import AnalysisError
from analysis.report.bench import BenchReportOptions, build_bench_report
from analysis.report.render import num, seconds
from tests.analysis.report_fixtures import BENCH_PLANNERS, read_cells, small_bench


@pytest.fixture(scope="module")
def bench_report(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    out = small_bench(tmp_path_factory.mktemp("bench"))
    path = build_bench_report(out, out / "report.html",
                              BenchReportOptions(n_resamples=999, n_trajectories=1))
    return out, path.read_text(encoding="utf-8")


def test_paper_table_numbers_equal_summary_csv(bench_report: tuple[Path, str]) -> None:
    out, html = bench_report
    summary = pd.read_csv(out / "summary.csv")
    cells = read_cells(html).cells
    seen = 0
    for row in summary.itertuples(index=False):
        for metric in ("SR", "MinD_m", "PL_m", "time_s"):
            match = [c for c in cells if c["row-planner"] == row.planner
                     and c.get("data-mode") == row.mode and c.get("data-metric") == metric]
            assert len(match) == 1, f"{row.planner} {row.mode} {metric}: {len(match)} cells"
            assert float(match[0]["data-v"]) == getattr(row, metric)  # the exact value
            fmt = seconds if metric == "time_s" else (lambda v: num(v, 3))
            assert match[0]["text"] == fmt(getattr(row, metric))
            seen += 1
    assert seen == len(summary) * 4 == len(BENCH_PLANNERS) * 4


def test_report_sections(bench_report: tuple[Path, str]) -> None:
    _out, html = bench_report
    parsed = read_cells(html)
    assert 'id="tost-table"' in html and "edge-mpc &minus; group-linear" in html
    for metric in ("MinD_m", "PL_m", "SR"):  # one TOST row per metric
        assert f"<td>{metric}</td>" in html
    assert 'id="ratio-table"' in html and "ped-linear" in html  # group vs pedestrian MinD
    assert parsed.images >= 2  # step-time bars and one trajectory figure
    assert "paper" in html and "Table I" in html


def test_the_source_is_printed_relative_to_the_working_directory(
        bench_report: tuple[Path, str], monkeypatch: pytest.MonkeyPatch) -> None:
    out, _html = bench_report
    monkeypatch.chdir(out.parent)
    html = build_bench_report(out.name, out / "again.html",
                              BenchReportOptions(n_resamples=99, n_trajectories=0)).read_text()
    assert f"{out.name}/trials.parquet" in html
    assert str(out.parent) not in html  # no absolute machine path


def test_missing_dir_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(AnalysisError, match="trials.parquet: no such file"):
        build_bench_report(tmp_path, tmp_path / "r.html")
    proc = subprocess.run([sys.executable, "-m", "crowdnav.cli", "report", "bench",
                           str(tmp_path)], capture_output=True, text=True, timeout=120,
                          check=False)
    assert proc.returncode != 0 and "trials.parquet: no such file" in proc.stderr


def test_all_rows_reports_every_run_added_to_one_folder(tmp_path: Path) -> None:
    """Two runs into one folder, one planner each: trials.parquet holds the last run's rows,
    ``all_rows`` (``--all-rows``) every finished job of the folder."""
    from analysis.bench import BenchConfig, run_bench
    from analysis.report.bench import load_trials

    for planner in ("straight", "ped-linear"):
        run_bench(BenchConfig(planners=(planner,), scenes=("synthetic",), trials="generated",
                              per_scenario=1, out=str(tmp_path)), progress=False)
    assert set(load_trials(tmp_path)["planner"]) == {"ped-linear"}
    both = load_trials(tmp_path, all_rows=True)
    assert len(both) == 4 and both["job_key"].is_unique  # 2 planners x 1 trial x 2 tasks
    assert set(both["planner"]) == {"straight", "ped-linear"}
    with pytest.raises(AnalysisError, match="no finished jobs"):
        load_trials(tmp_path / "empty", all_rows=True)


# --------------------------------------------------------------------------- order, counts
SHUFFLED = ("straight", "edge-mpc-pure", "group-conv", "ped-nopred-boundary", "crowdattn-rl",
            "edge-mpc", "ped-linear", "ped-nopred", "group-linear")
"""Planners in no sensible order: the paper's methods, the learned baseline, two variants of
ours and a planner the paper does not have."""
PAPER_ORDER = ["ped-nopred", "ped-linear", "group-linear", "group-conv", "edge-mpc",
               "crowdattn-rl", "ped-nopred-boundary", "edge-mpc-pure", "straight"]


def test_planner_order_is_the_papers() -> None:
    from analysis.report.bench_layout import order_planners, planner_place

    assert order_planners(SHUFFLED, "perfect") == PAPER_ORDER
    assert order_planners(["edge-mpc", "lidar-linear-boundary", "group-linear", "lidar-linear",
                           "lidar-nopred", "group-conv"], "lidar") == [
        "lidar-nopred", "lidar-linear", "group-linear", "group-conv", "edge-mpc",
        "lidar-linear-boundary"]
    assert order_planners(["zeta", "alpha", "edge-mpc"], "perfect") == ["edge-mpc", "alpha",
                                                                        "zeta"]
    pure = planner_place("edge-mpc-pure", "perfect")
    assert (pure.kind, pure.base, pure.extra) == ("variant", "edge-mpc", True)
    assert "variant of edge-mpc" in pure.label and "not in the paper" in pure.label
    assert planner_place("crowdattn-rl", "perfect").kind == "learned"
    assert planner_place("straight", "perfect").kind == "other"


def _trials(planners: tuple[str, ...], drop: dict[str, int]) -> pd.DataFrame:
    """A hand-made per-trial table, offline / perfect: 2 scenes x 2 tasks x 3 trials; each
    planner's values vary by trial; ``drop[p]`` = how many trials planner ``p`` lacks (its
    last ones, all in zara1 / cross). Its MinD on those is 50 m for every other planner, so
    a comparison that used them would show."""
    rows = []
    trials = [(scene, task, 10 * i + k) for i, (scene, task) in enumerate(
        [("eth", "flow"), ("eth", "cross"), ("zara1", "flow"), ("zara1", "cross")])
        for k in range(3)]
    for j, p in enumerate(planners):
        for t, (scene, task, tid) in enumerate(trials):
            if t >= len(trials) - drop.get(p, 0):
                continue
            last = t >= len(trials) - max(drop.values(), default=0)
            rows.append({"planner": p, "mode": "offline", "perception": "perfect",
                         "scene": scene, "task": task, "trial_id": tid,
                         "success": True, "collision": False, "timeout": False,
                         "min_ped_dist_all_m": 50.0 if last else 1.0 + 0.1 * j + 0.01 * t,
                         "min_ped_dist_m": 1.2 + 0.1 * j, "path_length_m": 20.0 + 0.3 * t,
                         "planner_time_mean_s": 0.001 * (j + 1)})
    return pd.DataFrame(rows)


def _table_rows(html: str, table_id: str) -> list[tuple[str, str]]:
    """(``data-planner`` of an ``ours`` row, "") or ("", a separator's text), in order."""
    import re
    from html import unescape

    start = html.index(f'id="{table_id}"')
    part = html[start:html.index("</table>", start)]
    return [(p, unescape(h)) for p, h in re.findall(
        r'<tr class="ours[^"]*" data-planner="([^"]+)"|'
        r'<tr class="section"><th[^>]*>([^<]+)</th>', part)]


def test_report_in_the_papers_order_with_incomplete_settings(tmp_path: Path) -> None:
    """Shuffled planners: Table I, the per-scenario tables and the step-time table list them
    in the paper's order, variants below a separator; group-linear ran 9 of the 12 trials:
    its row says ``n = 9 of 12`` and the TOST and the MinD ratio pair it on those 9 only."""
    import re
    from html import unescape

    from analysis.report.bench import build_bench_report

    df = _trials(SHUFFLED, {"group-linear": 3})
    df.sample(frac=1.0, random_state=1).to_parquet(tmp_path / "trials.parquet")
    html = build_bench_report(tmp_path, tmp_path / "r.html", BenchReportOptions(
        n_resamples=199, n_trajectories=0)).read_text(encoding="utf-8")
    rows = _table_rows(html, "paper-table-I")
    names = [p for p, _ in rows if p]
    assert names == PAPER_ORDER
    heads = [(i, h) for i, (_, h) in enumerate(rows) if h]
    assert [h for _, h in heads] == [
        "Variants of the paper's methods (ours, not methods of the paper)",
        "Planners not in the paper"]
    assert rows[heads[0][0] + 1][0] == "ped-nopred-boundary"  # right after the separator
    assert rows[heads[1][0] + 1][0] == "straight"
    assert "variant of ped-nopred (ours, not in the paper)" in unescape(html)

    start = html.index('data-planner="group-linear" data-table="I"')
    row = html[start:html.index("</tr>", start)]
    assert "n = 9 of 12" in row and "incomplete-setting" in row
    other = html[html.index('data-planner="edge-mpc" data-table="I"'):]
    assert "n = " not in other[:other.index("</tr>")]  # complete: just 12
    assert "group-linear offline/perfect: n = 9 of 12 trials" in html  # the conclusions

    # TOST: edge-mpc vs group-linear on the 9 trials both ran (edge-mpc's other 3 have
    # MinD 50 m: over all 12 its mean would be far from over the 9)
    start = html.index('id="tost-table"')
    tost = read_cells(html[start:html.index("</table>", start)]).cells
    edge = df[df["planner"] == "edge-mpc"]
    common = edge[edge["trial_id"].isin(df.loc[df["planner"] == "group-linear", "trial_id"])]
    assert len(common) == 9
    mind = [float(c["data-v"]) for c in tost if c["data-v"]][:1]  # mean_a of the MinD row
    assert mind == [pytest.approx(common["min_ped_dist_all_m"].mean())]
    assert '9 of 12</span></td>' in html[start:html.index("</table>", start)]
    assert "edge-mpc vs group-linear (9 paired trials, the ones both ran, of 12)" in html
    ratio = html[html.index('id="ratio-table"'):]
    ratio = ratio[:ratio.index("</table>")]
    start = ratio.index('data-group="group-linear" data-ped="ped-nopred"')
    assert "9 of 12" in ratio[start:ratio.index("</tr>", start)]

    # one order for every table: the per-scenario columns and the step-time rows
    start = html.index('class="scenario-table"')
    head = html[start:html.index("</tr>", start)]
    assert re.findall(r'class="group" data-planner="([^"]+)"', head) == PAPER_ORDER
    start = html.index('id="steptime-table"')
    st = re.findall(r'<tr data-planner="([^"]+)"', html[start:html.index("</table>", start)])
    assert st == PAPER_ORDER
    scen = re.findall(r"<tr><td>(\w+)</td><td>(\w+)</td>", html[html.index('id="scenarios"'):])
    assert scen[:4] == [("eth", "flow"), ("eth", "cross"), ("zara1", "flow"),
                        ("zara1", "cross")]


def test_paired_comparisons_use_the_common_trials() -> None:
    """equivalence_table and mind_ratio pair on the trials both planners ran: the result
    equals the one on a table cut to those trials beforehand."""
    import numpy as np

    from analysis.stats import equivalence_table, mind_ratio

    df = _trials(("ped-nopred", "group-linear", "edge-mpc"), {"group-linear": 3})
    cut = df[df["trial_id"].isin(df.loc[df["planner"] == "group-linear", "trial_id"])]
    kw: dict[str, Any] = dict(reference="edge-mpc", others=["group-linear"], n_resamples=199)
    full = equivalence_table(df, rng=np.random.default_rng(0), **kw)
    same = equivalence_table(cut, rng=np.random.default_rng(0), **kw)
    pd.testing.assert_frame_equal(full, same)
    assert set(full["n"]) == {9}
    r_full = mind_ratio(df, rng=np.random.default_rng(0), n_resamples=199)
    r_cut = mind_ratio(cut, rng=np.random.default_rng(0), n_resamples=199)
    row = r_full[(r_full["group"] == "group-linear") & (r_full["ped"] == "ped-nopred")]
    assert int(row["n"].iloc[0]) == 9
    pd.testing.assert_frame_equal(row.reset_index(drop=True), r_cut[
        (r_cut["group"] == "group-linear") & (r_cut["ped"] == "ped-nopred")].reset_index(
        drop=True))


def test_variants_are_extra_rows_of_the_comparisons(tmp_path: Path) -> None:
    """The MinD ratio lists the variants (pure edge-MPC, boundary-distance pedestrian MPC) as
    extra rows below the paper's pairs; the TOST has group-conv among the paper's methods
    and edge-mpc-pure below the separator."""
    import re
    from html import unescape

    from analysis.report.bench import build_bench_report

    _trials(SHUFFLED, {}).to_parquet(tmp_path / "trials.parquet")
    html = unescape(build_bench_report(tmp_path, tmp_path / "r.html", BenchReportOptions(
        n_resamples=199, n_trajectories=0)).read_text(encoding="utf-8"))
    ratio = html[html.index('id="ratio-table"'):]
    ratio = ratio[:ratio.index("</table>")]
    found = re.findall(r'<tr class="section"><th[^>]*>([^<]+)</th>|'
                       r'data-group="([^"]+)" data-ped="([^"]+)"', ratio)
    assert [(g, p) for _h, g, p in found[:6]] == [
        (g, p) for g in ("group-linear", "group-conv", "edge-mpc")
        for p in ("ped-nopred", "ped-linear")]
    heads = [i for i, (h, _g, _p) in enumerate(found) if h]
    assert len(heads) == 1 and found[heads[0]][0].startswith("Variants")
    below = {(g, p) for _h, g, p in found[heads[0] + 1:]}
    assert ("edge-mpc-pure", "ped-nopred") in below
    assert ("edge-mpc", "ped-nopred-boundary") in below
    assert all("-pure" in g or "-boundary" in p for g, p in below)
    assert not any("-pure" in g or "-boundary" in p for _h, g, p in found[:heads[0]])
    tost = html[html.index('id="tost-table"'):]
    tost = tost[:tost.index("</table>")]
    order = list(dict.fromkeys(re.findall(r'data-b="([^"]+)"', tost)))
    assert order == ["group-linear", "group-conv", "edge-mpc-pure"]


def test_tables_as_files_hold_the_reports_numbers(tmp_path: Path) -> None:
    """``--tables``: paper_tables.csv is the summary beside the paper (edge-mpc's paper row
    from analysis.paper), tost.csv and mind_ratio.csv the report's comparisons; tables.md
    prints the same numbers, the variants below their heading, the incomplete setting
    named."""
    from analysis.paper import TABLE_I_PERFECT
    from analysis.summary import summary_table

    df = _trials(SHUFFLED, {"group-linear": 3})
    df.to_parquet(tmp_path / "trials.parquet")
    build_bench_report(tmp_path, tmp_path / "r.html", BenchReportOptions(
        n_resamples=199, n_trajectories=0, tables=str(tmp_path / "tables")))
    folder = tmp_path / "tables"
    rows = pd.read_csv(folder / "paper_tables.csv")
    summary = summary_table(df)
    assert sorted(rows["planner"]) == sorted(summary["planner"]) and len(rows) == len(SHUFFLED)
    for r in summary.itertuples():
        got = rows[rows["planner"] == r.planner].iloc[0]
        assert got["SR_ours"] == pytest.approx(r.SR) and got["n_trials"] == r.n_trials
        assert got["MinD_m_ours"] == pytest.approx(r.MinD_m)
    edge = rows[rows["planner"] == "edge-mpc"].iloc[0]
    paper = TABLE_I_PERFECT["edge-mpc"][0]  # offline: SR, MinD, PL, time
    assert (edge["SR_paper"], edge["MinD_m_paper"]) == pytest.approx(paper[:2])
    # by hand: the mean of the 4 scenario means; trials t = 0..8 have MinD 1 + 0.1 j + 0.01 t
    # (j: the planner's place in SHUFFLED), the 3 trials of zara1/cross 50 m
    j = SHUFFLED.index("edge-mpc")
    assert edge["MinD_m_ours"] == pytest.approx(0.75 * (1.0 + 0.1 * j) + 0.01 * (1 + 4 + 7) / 4
                                                + 50.0 / 4)
    tost = pd.read_csv(folder / "tost.csv")
    assert set(tost["b"]) >= {"group-linear", "edge-mpc-pure"} and set(tost["a"]) == {
        "edge-mpc"}
    assert (tost.loc[tost["b"] == "group-linear", "n"] == 9).all()  # the common trials
    ratio = pd.read_csv(folder / "mind_ratio.csv")
    assert ((ratio["more_pct"] - 100 * (ratio["ratio"] - 1)).abs() < 1e-9).all()
    md = (folder / "tables.md").read_text(encoding="utf-8")
    line = next(x for x in md.splitlines() if x.startswith("| edge-mpc |"))
    assert f"{edge['SR_ours']:.3f} / {edge['MinD_m_ours']:.3f} / {edge['PL_m_ours']:.2f}" in line
    assert f"[paper {paper[0]:.3f} / {paper[1]:.3f}" in line
    lines = md.splitlines()
    head = lines.index("| *Variants of the paper's methods (ours, not methods of the paper)* | |")
    assert lines[head + 1].startswith("| ped-nopred-boundary: variant of ped-nopred")
    assert "group-linear offline/perfect: n = 9 of 12 trials" in md
    assert "n = 9 of 12; " in next(x for x in lines if x.startswith("| group-linear |"))
    assert "## TOST" in md and "## MinD ratio" in md


def test_the_steptime_figure_opens_with_its_legend_and_axis() -> None:
    """With ~30 planner x setting rows the step-time figure is taller than a screen: its
    legend and x tick labels are at the top, above the first row, the ticks again at the
    bottom, and the 100 ms label inside the axes (not over the top tick labels)."""
    from analysis.report.bench import steptime_axes
    from planners.types import STAGES

    rows = [{"planner": f"p{i}", "mode": "offline", "perception": "perfect", "n": 3,
             "total_ms": 10.0 + i, **{f"{s}_ms": 1.0 + j for j, s in enumerate(STAGES)}}
            for i in range(30)]
    fig, ax = steptime_axes(pd.DataFrame(rows))
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    axes = ax.get_window_extent(r)
    legend = fig.legends[0].get_window_extent(r)
    assert legend.y0 >= axes.y1  # above the axes (display y grows upwards)
    assert {t.get_text() for t in fig.legends[0].get_texts()} == {"total", *STAGES}
    assert "ms" in fig.legends[0].get_title().get_text()  # the unit where the reader starts
    top = [t for t in ax.xaxis.get_ticklabels() if t.get_visible() and t.get_text()]
    assert ax.xaxis.get_tick_params()["labeltop"] and ax.xaxis.get_tick_params()["labelbottom"]
    assert top
    label = next(t for t in ax.texts if t.get_text().startswith("100 ms"))
    box = label.get_window_extent(r)
    assert axes.y0 <= box.y0 and box.y1 <= axes.y1 + 1
    import matplotlib.pyplot as plt

    plt.close(fig)
