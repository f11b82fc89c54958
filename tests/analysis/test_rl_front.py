"""analysis.rl_front: policies side by side against the issue-23 bars, on hand-made rows."""

from __future__ import annotations

import pandas as pd
import pytest

from analysis.rl_front import front_table, load_trials, main


def _row(scene: str, task: str, outcome: str, path: float, mind: float = 1.0,
         sweep: str = '{"checkpoint": "a.pt"}', trial: int = 0) -> dict:
    # start (0, 0), goal (10, 0): straight line 10 m
    return {"planner": "crowdattn-rl", "mode": "offline", "perception": "perfect",
            "trial_id": trial, "scene": scene, "task": task, "success": outcome == "success",
            "collision": outcome == "collision", "timeout": outcome == "timeout",
            "outcome": outcome, "min_ped_dist_all_m": mind, "min_ped_dist_m": mind,
            "path_length_m": path, "planner_time_mean_s": 0.001, "start_x_m": 0.0,
            "start_y_m": 0.0, "goal_x_m": 10.0, "goal_y_m": 0.0, "sweep": sweep}


def _trials() -> pd.DataFrame:
    rows = [
        # univ cross: 1 of 2 succeed; univ flow: 2 of 2 -> SR_univ = (0.5 + 1) / 2 = 0.75
        _row("univ", "cross", "success", 12.0), _row("univ", "cross", "collision", 5.0),
        _row("univ", "flow", "success", 11.0), _row("univ", "flow", "success", 20.0),
        # eth cross: 1 of 1; eth flow: 0 of 1 (time-out) -> SR_eth = 0.5
        _row("eth", "cross", "success", 10.0), _row("eth", "flow", "timeout", 30.0),
    ]
    return pd.DataFrame([{**r, "trial_id": i, "job_key": f"a{i}"} for i, r in enumerate(rows)])


def test_the_layout_the_scenes_and_the_bars_by_hand() -> None:
    t = front_table({"a": _trials()})
    (r,) = t.to_dict("records")
    assert r["SR"] == pytest.approx((0.5 + 1 + 1 + 0) / 4)  # the mean of 4 scene x task means
    assert (r["SR_univ"], r["SR_eth"]) == (pytest.approx(0.75), pytest.approx(0.5))
    # PL: scene x task means 8.5, 15.5, 10, 30 -> 16.0
    assert r["PL_m"] == pytest.approx((8.5 + 15.5 + 10 + 30) / 4)
    assert (r["collisions"], r["timeouts"], r["n_trials"]) == (1, 1, 6)
    assert r["path_ratio"] == pytest.approx(1.15)  # successes 1.2, 1.1, 2.0, 1.0: median 1.15
    # bars: SR 0.625 no, MinD 1.0 yes, PL 16 yes, UNIV 0.75 no
    assert r["bars_met"] == "2/4"
    with pytest.raises(ValueError, match="no online"):
        front_table({"a": _trials()}, mode="online")


def test_a_folder_holds_one_policy_and_the_command_writes_the_table(tmp_path, capsys) -> None:
    one, two = tmp_path / "one", tmp_path / "two"
    (one / "rows").mkdir(parents=True)
    _trials().to_parquet(one / "rows" / "part.parquet")
    other = _trials().assign(sweep='{"checkpoint": "b.pt"}')
    mixed = pd.concat([_trials(), other.assign(job_key="b" + other["job_key"])])
    (two / "rows").mkdir(parents=True)
    mixed.to_parquet(two / "rows" / "part.parquet")
    assert len(load_trials(one)) == 6
    with pytest.raises(ValueError, match="2 settings"):
        load_trials(two)
    with pytest.raises(FileNotFoundError, match="no rows"):
        load_trials(tmp_path / "none")
    out = tmp_path / "front.csv"
    fig = tmp_path / "front.png"
    assert main([f"x={one}", f"y={one}", "--csv", str(out), "--figure", str(fig)]) == 0
    table = pd.read_csv(out)
    assert list(table["label"]) == ["x", "y"] and table["SR"].tolist() == [0.625, 0.625]
    assert fig.stat().st_size > 5000
    with pytest.raises(SystemExit):
        main([f"z={two}"])
    assert "2 settings" in capsys.readouterr().err
