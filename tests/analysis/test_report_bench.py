"""The benchmark report from a small real benchmark run: its numbers equal summary.csv."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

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
