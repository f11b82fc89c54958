"""``crowdnav bench`` and ``crowdnav bench demo`` through the real dispatcher (the platform
``crowdnav demo``: ``tests/e2e/test_demo.py``)."""

from __future__ import annotations

import argparse
import importlib
from dataclasses import replace

import pandas as pd
import pytest

from crowdnav.cli import build_parser, main
from crowdnav.commands import COMMANDS, module_name
from planners import registry
from planners.paths import ENV_BENCHMARKS, ENV_DATASET, ENV_SHARED


def _err_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


def test_unknown_planner_lists_the_names(capsys):
    assert main(["bench", "--planners", "straight,warp-drive"]) == 2
    line = _err_line(capsys)
    assert line.startswith("crowdnav bench: error: unknown planner 'warp-drive'")
    assert "known planners:" in line and "straight" in line


def test_unknown_scene(capsys):
    assert main(["bench", "--planners", "straight", "--scenes", "eth,mars"]) == 2
    line = _err_line(capsys)
    assert "unknown scene 'mars'" in line and "synthetic" in line


def test_synthetic_needs_generated_trials(capsys):
    assert main(["bench", "--planners", "straight", "--scenes", "synthetic"]) == 2
    assert "use --trials generated" in _err_line(capsys)


def test_missing_data_says_where_to_get_it(capsys, monkeypatch, tmp_path):
    monkeypatch.setenv(ENV_DATASET, str(tmp_path / "nowhere"))
    assert main(["bench", "--planners", "straight", "--scenes", "eth"]) == 2
    line = _err_line(capsys)
    assert "needs the ETH/UCY data" in line and "--dataset-root" in line
    assert str(tmp_path / "nowhere") in line


def test_missing_trial_list(capsys, monkeypatch, tmp_path):
    (tmp_path / "data").mkdir()
    monkeypatch.setenv(ENV_DATASET, str(tmp_path / "data"))
    monkeypatch.setenv(ENV_SHARED, str(tmp_path / "no-shared"))
    monkeypatch.delenv(ENV_BENCHMARKS, raising=False)
    assert main(["bench", "--planners", "straight", "--scenes", "eth"]) == 2
    assert "G-MPC trial list is missing" in _err_line(capsys)


def test_bad_number_is_an_argparse_error(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["bench", "--planners", "straight", "--per-scenario", "0"])
    assert exc.value.code == 2
    assert "expected a positive integer" in capsys.readouterr().err


def test_bench_end_to_end_on_synthetic(capsys, tmp_path):
    out = tmp_path / "b"
    argv = ["bench", "--planners", "straight", "--scenes", "synthetic", "--trials", "generated",
            "--per-scenario", "1", "--modes", "offline,online", "--out", str(out),
            "--no-progress"]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    df = pd.read_parquet(out / "trials.parquet")
    assert len(df) == 2 * 2  # 2 tasks x 2 modes
    assert set(df["mode"]) == {"offline", "online"} and set(df.planner) == {"straight"}
    summary = pd.read_csv(out / "summary.csv")
    assert summary["mode"].tolist() == ["offline", "online"]
    assert summary.n_trials.tolist() == [2, 2] and summary.n_scenarios.tolist() == [2, 2]
    sr = df.groupby(["mode", "task"]).success.mean().groupby("mode").mean()
    assert summary.SR.tolist() == pytest.approx([sr["offline"], sr["online"]])
    assert "straight" in printed and "summary.csv" in printed and "4 run" in printed
    # a second run resumes: nothing to do, same table
    assert main(argv) == 0
    assert "0 run, 4 already stored" in capsys.readouterr().out


def test_demo_writes_table_and_figure(capsys, tmp_path):
    out = tmp_path / "demo"
    assert main(["bench", "demo", "--planners", "straight", "--trials", "1", "--out", str(out),
                 "--no-progress"]) == 0
    printed = capsys.readouterr().out
    df = pd.read_parquet(out / "trials.parquet")
    assert len(df) == 4 and set(df.scene) == {"synthetic"}
    summary = pd.read_csv(out / "summary.csv")
    assert summary["mode"].tolist() == ["offline", "online"]
    assert summary.n_trials.tolist() == [2, 2]  # 1 trial x 2 tasks per mode
    png = (out / "trajectories.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    assert "straight" in printed and "trajectories.png" in printed


class _Broken(registry.StraightPlanner):
    def act(self, obs):
        raise ImportError("no checkpoint here")


def _register_broken(monkeypatch, name: str) -> None:
    spec = replace(registry.PLANNERS["straight"], name=name, build=lambda s: _Broken())
    monkeypatch.setitem(registry._REGISTRY, name, spec)


@pytest.mark.parametrize("argv", [["bench", "demo"]], ids=["bench-demo"])
def test_demo_fails_naming_a_planner_that_raises(argv, capsys, monkeypatch, tmp_path):
    _register_broken(monkeypatch, "broken")
    out = tmp_path / "d"
    rc = main([*argv, "--planners", "straight,broken", "--trials", "1", "--out", str(out),
               "--no-progress"])
    assert rc == 2
    assert _err_line(capsys) == (f"crowdnav {argv[0]}: error: 1 of 2 planners cannot run: "
                                 "broken: ImportError: no checkpoint here")
    assert not (out / "trials.parquet").exists()  # stopped before the grid


def test_default_demo_fails_when_a_default_planner_raises(capsys, monkeypatch, tmp_path):
    _register_broken(monkeypatch, "group-linear")  # one of the demo's default planners
    assert main(["bench", "demo", "--trials", "1", "--out", str(tmp_path / "d"),
                 "--no-progress"]) == 2
    assert "group-linear: ImportError: no checkpoint here" in _err_line(capsys)


def test_bench_needs_planners_without_demo(capsys):
    assert main(["bench", "--scenes", "synthetic", "--trials", "generated"]) == 2
    assert "--planners is required" in _err_line(capsys)


def test_every_command_module_has_the_interface():
    for name in COMMANDS:
        module = importlib.import_module(module_name(name))
        parser = argparse.ArgumentParser()
        module.add_arguments(parser)
        assert callable(module.run), name
    parser = build_parser("steptime")
    args = parser.parse_args(["steptime", "--data-root", "/x", "--planners", "a,b"])
    assert (args.data_root, args.planners) == ("/x", ("a", "b"))
