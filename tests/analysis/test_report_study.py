"""The study report from a database made by the study app's own services."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from studyapp.reports.study import build_study_report, is_simulated, smallest_p
from tests.analysis.report_fixtures import REAL_RATINGS, read_cells, study_database


@pytest.fixture(scope="module")
def study(tmp_path_factory: pytest.TempPathFactory) -> tuple[object, int, Path, str]:
    path = tmp_path_factory.mktemp("study") / "study.db"
    database, study_id = study_database(path)
    out = build_study_report(database, study_id, path.parent / "report.html")
    return database, study_id, path, out.read_text(encoding="utf-8")


def _rows(html: str, table_id: str) -> list[dict[str, str]]:
    start = html.index(f'id="{table_id}"')
    end = html.index("</table>", start)
    return read_cells(html[start:end]).cells


def test_wilcoxon_numbers_equal_the_database(study: tuple[object, int, Path, str]) -> None:
    database, study_id, _path, html = study
    from studyapp.exports import ratings_frame

    with database.read() as s:  # type: ignore[attr-defined]
        df = ratings_frame(session=s, study_id=study_id)
    real = df[~df["participant_code"].str.startswith("SIM-")]
    cells = _rows(html, "wilcoxon-real")
    by_stat = {}
    for c in cells:
        by_stat.setdefault(c.get("data-stat"), []).append(float(c["data-v"]) if c["data-v"]
                                                         else np.nan)
    # medians per scenario x item x planner straight from the database, in table order
    exp_a, exp_b = [], []
    for scenario in ("cross", "flow"):
        for item in ("naturalness", "comfort"):
            part = real[(real["scenario"] == scenario) & (real["item"] == item)]
            exp_a.append(part[part["condition"] == "edge-mpc"]["value"].astype(float).median())
            exp_b.append(part[part["condition"] == "crowdattn-rl"]["value"].astype(float)
                         .median())
    assert sorted(by_stat["median_a"]) == sorted(exp_a)
    assert sorted(by_stat["median_b"]) == sorted(exp_b)
    # cross / naturalness by hand: d = 3, 3, 1, 4, 2, 3 all positive: W = 0,
    # mid-ranks 4, 4, 1, 6, 2, 4 -> T- = 0, exact-conditional p = 2/64, r_rb = +1
    d = np.subtract(REAL_RATINGS[("cross", "edge-mpc")]["naturalness"],
                    REAL_RATINGS[("cross", "crowdattn-rl")]["naturalness"])
    assert (d > 0).all()
    start = html.index('data-scenario="cross" data-item="naturalness"')
    row = read_cells(html[start:html.index("</tr>", start)]).cells
    stats = {c.get("data-stat"): float(c["data-v"]) for c in row if c.get("data-stat")}
    assert stats["W"] == 0 and stats["p"] == pytest.approx(2 / 64) and stats["r_rb"] == 1.0
    # flow / comfort: identical ratings, no non-zero difference: no p, not in the family; so
    # Holm runs over 3 tests and the smallest p becomes 3 x 2/64
    assert stats["p_holm"] == pytest.approx(3 * 2 / 64)
    start = html.index('data-scenario="flow" data-item="comfort"')
    row = read_cells(html[start:html.index("</tr>", start)]).cells
    assert {c.get("data-stat"): c["data-v"] for c in row}["p"] == ""
    assert smallest_p(6) == pytest.approx(2 / 64)
    assert "Holm over the 3 tests" in html


def test_simulated_participants_apart_and_labelled(study: tuple[object, int, Path, str]) -> None:
    _db, _sid, _path, html = study
    assert 'id="wilcoxon-real"' in html and 'id="wilcoxon-sim"' in html
    assert "6 real and 6 simulated participants" in html
    real_cells = _rows(html, "wilcoxon-real")
    sim_cells = _rows(html, "wilcoxon-sim")
    # simulated: all edge-mpc 6, crowdattn-rl 4 -> medians 6 and 4 in every row; real differ
    assert {float(c["data-v"]) for c in sim_cells if c.get("data-stat") == "median_a"} == {6.0}
    assert {float(c["data-v"]) for c in real_cells if c.get("data-stat") == "median_a"} != {6.0}
    sim_section = html[html.index('id="ratings-sim"'):html.index('id="outcomes"')]
    assert sim_section.count("simulated") >= 4
    assert is_simulated("SIM-001", "v1") and is_simulated("P-1", "simulated-demo")
    assert not is_simulated("T-001", "v1")


def test_run_metrics_equal_the_logs(study: tuple[object, int, Path, str]) -> None:
    database, _sid, _path, html = study
    from sqlmodel import select

    from studyapp.models.robot import RobotRun
    from studyapp.services import robot

    cells = _rows(html, "runs-table")
    with database.read() as s:  # type: ignore[attr-defined]
        runs = list(s.exec(select(RobotRun)))
        assert len(runs) == 2
        for run in runs:
            m = robot.run_metrics(session=s, run_pk=run.id or 0)
            start = html.index(f'<tr data-trial="{run.trial_id}">')
            row = read_cells(html[start:html.index("</tr>", start)]).cells
            got = {c["data-metric"]: float(c["data-v"]) if c["data-v"] else None
                   for c in row if c.get("data-metric")}
            assert got["duration_s"] == m.duration_s
            assert got["path_length_m"] == m.path_length_m
            assert got["min_dist_true_people_m"] == m.min_dist_true_people_m
            assert got["min_dist_tracked_people_m"] == m.min_dist_tracked_people_m
            assert got["paused_s"] == m.paused_s
            assert got["step_ms_mean"] == m.step_ms_mean
    assert len(cells) >= 2 * 5
    assert "collision" in html and "reached_goal" in html


def test_cli_writes_the_report(study: tuple[object, int, Path, str], tmp_path: Path) -> None:
    _db, study_id, path, _html = study
    out = tmp_path / "r.html"
    proc = subprocess.run([sys.executable, "-m", "crowdnav.cli", "report", "study", "--db",
                           f"sqlite:///{path}", "--study", str(study_id), "--out", str(out)],
                          capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == 0, proc.stderr
    assert 'id="wilcoxon-real"' in out.read_text(encoding="utf-8")
    bad = subprocess.run([sys.executable, "-m", "crowdnav.cli", "report", "study", "--db",
                          f"sqlite:///{path}", "--study", "999", "--out", str(out)],
                         capture_output=True, text=True, timeout=300, check=False)
    assert bad.returncode != 0 and "999" in bad.stderr
