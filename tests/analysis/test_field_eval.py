"""``crowdnav field-eval`` and its table (analysis.matching.field_drive_table): issue 23's
field-drive bars against hand-made runs, the camera's unit keys, and a real run of the command."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pandas as pd
import pytest

from analysis.matching import FIELD_DRIVE_BARS, FieldUnit, field_drive_table
from crowdnav.cli import main
from tests.analysis.test_matching import _field_run


def test_field_drive_table_by_hand() -> None:
    rows = [_field_run("rl", "cross", "goal", m, 8.0, d, s)
            for m, d, s in ((0.9, 12.0, 2.0), (0.51, 14.0, 9.5), (1.3, 13.0, 1.0))]
    rows += [_field_run("rl", "flow", "goal", 0.7, 8.0, 11.0, 1.0),
             _field_run("rl", "flow", "left_field", 1.5, 3.0, 5.0, 1.0)]
    rows += [_field_run("mpc", "cross", "goal", 0.49, 8.0, 11.0, 1.0),
             _field_run("mpc", "flow", "goal", 0.8, 8.0, 11.0, 10.5)]
    t = field_drive_table(pd.DataFrame(rows)).set_index(["planner", "scenario"])
    cross = t.loc[("rl", "cross")]
    assert (cross["runs"], cross["at_goal"], cross["collisions"]) == (3, 3, 0)
    assert cross["min_dist_m"] == pytest.approx(0.51)
    assert cross["median_min_dist_m"] == pytest.approx(0.9)
    assert cross["median_step_ms"] == pytest.approx(2.0)
    assert cross["max_step_p95_ms"] == pytest.approx(9.5)
    assert cross["duration_s"] == pytest.approx(13.0) and bool(cross["passes"])
    assert t.loc[("rl", "flow"), "at_goal"] == 1 and not t.loc[("rl", "flow"), "passes"]
    assert not t.loc[("mpc", "cross"), "passes"]  # 0.49 m < 0.5 m
    assert not t.loc[("mpc", "flow"), "passes"]  # 10.5 ms > 10 ms
    assert FIELD_DRIVE_BARS == {"min_dist_m": 0.5, "step_ms": 10.0}


def test_a_camera_run_has_its_own_key_and_a_scan_run_keeps_the_old_one() -> None:
    unit = FieldUnit("crowdattn-rl", "cross", 0, 0, 17, (0, 1, 2))
    old = "field-" + hashlib.sha256(json.dumps(
        ["crowdattn-rl", "cross", [0, 1, 2], 17]).encode()).hexdigest()[:20]
    assert unit.key == old
    cam = FieldUnit("crowdattn-rl", "cross", 0, 0, 17, (0, 1, 2), camera=True)
    assert cam.key != old and cam.key.startswith("field-")


def test_field_eval_runs_every_order_and_resumes(tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "fe"
    args = ["field-eval", "--planner", "crowdattn-rl", "--scenario", "flow", "--seeds", "1",
            "--camera", "--out", str(out)]
    rc = main(args)
    printed = capsys.readouterr().out
    trials = pd.read_parquet(out / "field" / "trials.parquet")
    assert len(trials) == 6 and sorted(trials["positions"]) == [
        "0,1,2", "0,2,1", "1,0,2", "1,2,0", "2,0,1", "2,1,0"]
    assert json.loads((out / "config.json").read_text())["camera"] is True
    table = pd.read_csv(out / "field_drive.csv")
    assert table["runs"].tolist() == [6] and "camera tracker" in printed
    assert rc == (0 if bool(table["passes"].all()) else 1)
    parts = {p.name: p.stat().st_mtime_ns for p in (out / "field" / "rows").glob("*.parquet")}
    assert len(parts) == 6
    assert main(args) == rc  # resumes: every run is stored, none runs again
    assert {p.name: p.stat().st_mtime_ns
            for p in (out / "field" / "rows").glob("*.parquet")} == parts
    assert pd.read_parquet(out / "field" / "trials.parquet").equals(trials)


def test_field_eval_unknown_planner_is_a_clear_error(tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["field-eval", "--planner", "warp-drive", "--out", str(tmp_path)]) != 0
    assert "warp-drive" in capsys.readouterr().err


def test_field_eval_params_reach_the_planner_and_the_key(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    missing = tmp_path / "nowhere.pt"
    assert main(["field-eval", "--planner", "crowdattn-rl", "--scenario", "flow", "--seeds", "1",
                 "--param", f"checkpoint={missing}", "--out", str(tmp_path / "a")]) != 0
    assert str(missing) in capsys.readouterr().err  # the planner was built with it
    assert main(["field-eval", "--planner", "crowdattn-rl", "--param", "checkpoint",
                 "--out", str(tmp_path / "b")]) != 0
    assert "KEY=VALUE" in capsys.readouterr().err
    plain = FieldUnit("crowdattn-rl", "flow", 0, 0, 3, (0, 1, 2))
    given = FieldUnit("crowdattn-rl", "flow", 0, 0, 3, (0, 1, 2), params=(("checkpoint", "x"),))
    assert given.key != plain.key
