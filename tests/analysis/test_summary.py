"""Summary math (mean over scenario means) and the paper tables, on hand-made tables."""

from __future__ import annotations

import math

import pandas as pd
import pytest

from analysis.paper import compare_to_paper, paper_table
from analysis.summary import (
    METRICS,
    SUMMARY_COLUMNS,
    format_summary,
    summary_table,
    write_summary,
)


def _row(planner, mode, scene, task, success, mind, pl, t, *, collision=False, timeout=False):
    # MinD over everyone is ``mind``; over the pedestrians past their grace 0.25 m more
    return {
        "planner": planner, "mode": mode, "perception": "perfect", "scene": scene, "task": task,
        "success": success, "collision": collision, "timeout": timeout,
        "min_ped_dist_all_m": mind, "min_ped_dist_m": mind + 0.25, "path_length_m": pl,
        "planner_time_mean_s": t,
    }


@pytest.fixture
def trials() -> pd.DataFrame:
    rows = [
        # a/offline: eth flow has 3 trials, eth cross 1 (unequal counts)
        _row("a", "offline", "eth", "flow", True, 1.0, 10.0, 0.1),
        _row("a", "offline", "eth", "flow", True, 2.0, 20.0, 0.2),
        _row("a", "offline", "eth", "flow", False, 3.0, 30.0, 0.3, collision=True),
        _row("a", "offline", "eth", "cross", True, 4.0, 40.0, 0.5),
        # a/online: one scenario, one time-out
        _row("a", "online", "hotel", "flow", False, 0.5, 5.0, 0.0002, timeout=True),
        _row("a", "online", "hotel", "flow", True, 1.5, 7.0, 0.0004),
        # b/offline: listed last, must stay last
        _row("b", "offline", "eth", "flow", True, 2.5, 12.0, 0.01),
    ]
    return pd.DataFrame(rows)


def test_mean_of_scenario_means_differs_from_pooled_mean(trials):
    s = summary_table(trials)
    assert list(s.columns) == list(SUMMARY_COLUMNS)
    assert list(zip(s.planner, s["mode"], strict=True)) == [
        ("a", "offline"), ("a", "online"), ("b", "offline")
    ]
    a = s.iloc[0]
    # scenario means: SR 2/3 and 1 -> 5/6 (pooled would be 3/4)
    assert a["SR"] == pytest.approx(5 / 6)
    assert a.MinD_m == pytest.approx((2.0 + 4.0) / 2)  # pooled 2.5
    assert a.MinD_collidable_m == pytest.approx((2.25 + 4.25) / 2)
    assert METRICS["MinD_m"] == "min_ped_dist_all_m"  # the paper's MinD: every pedestrian
    assert a.PL_m == pytest.approx((20.0 + 40.0) / 2)  # pooled 25
    assert a.time_s == pytest.approx((0.2 + 0.5) / 2)  # pooled 0.275
    assert (a.n_scenarios, a.n_trials, a.collisions, a.timeouts) == (2, 4, 1, 0)
    on = s.iloc[1]
    assert (on.SR, on.MinD_m, on.PL_m) == pytest.approx((0.5, 1.0, 6.0))
    assert (on.n_scenarios, on.n_trials, on.collisions, on.timeouts) == (1, 2, 0, 1)
    b = s.iloc[2]
    assert (b.SR, b.MinD_m, b.n_trials) == (1.0, 2.5, 1)


def test_summary_rejects_missing_columns(trials):
    with pytest.raises(ValueError, match="min_ped_dist_all_m"):
        summary_table(trials.drop(columns=["min_ped_dist_all_m"]))
    with pytest.raises(ValueError, match="min_ped_dist_m"):
        summary_table(trials.drop(columns=["min_ped_dist_m"]))


def test_format_and_write(trials, tmp_path):
    s, path = write_summary(trials, tmp_path)
    back = pd.read_csv(path)
    assert back.SR.tolist() == pytest.approx(s.SR.tolist())
    text = format_summary(s)
    lines = text.splitlines()
    assert len(lines) == 2 + 3
    assert lines[2].split()[:3] == ["a", "offline", "perfect"]
    assert "0.833" in lines[2]
    assert "<0.001" in lines[3]  # a/online time 0.0003 s


def test_paper_table_values():
    p = paper_table()
    assert len(p) == 2 * 9 + 2 * 6
    row = p[(p.planner == "group-conv") & (p["mode"] == "online") & (p.perception == "lidar")]
    assert row.time_s.item() == 1.343 and row.table.item() == "II"
    ped = p[(p.planner == "ped-nopred") & (p["mode"] == "offline")]
    assert ped.time_below.item() and ped.time_s.item() == 0.001
    edge = p[(p.planner == "edge-mpc") & (p.perception == "perfect") & (p["mode"] == "offline")]
    assert (edge.SR.item(), edge.MinD_m.item(), edge.PL_m.item()) == (0.971, 1.578, 22.29)


def test_compare_to_paper():
    ours = pd.DataFrame(
        [
            {"planner": "edge-mpc", "mode": "offline", "perception": "perfect", "n_trials": 10,
             "SR": 0.9, "MinD_m": 1.6, "PL_m": 22.0, "time_s": 0.05},
            {"planner": "straight", "mode": "offline", "perception": "perfect", "n_trials": 10,
             "SR": 0.5, "MinD_m": 0.3, "PL_m": 15.0, "time_s": 0.0},
        ]
    )
    c = compare_to_paper(ours)
    assert c.planner.tolist() == ["edge-mpc", "straight"]
    assert c.SR_diff[0] == pytest.approx(0.9 - 0.971)
    assert c.MinD_m_paper[0] == 1.578 and c.time_s_diff[0] == pytest.approx(0.05 - 0.190)
    assert c.in_paper.tolist() == [True, False]
    assert math.isnan(c.SR_paper[1]) and c.SR_ours[1] == 0.5
