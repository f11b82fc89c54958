"""``crowdnav bench`` and ``crowdnav demo`` through the real dispatcher."""

from __future__ import annotations

import importlib.util

import pandas as pd
import pytest

from crowdnav.cli import main
from planners.paths import ENV_BENCHMARKS, ENV_DATASET, ENV_SHARED

HAVE_SIM = all(
    importlib.util.find_spec(m) is not None
    for m in ("planners.sim.env", "planners.sim.episode", "planners.sim.trials")
)
needs_sim = pytest.mark.skipif(not HAVE_SIM, reason="planners.sim env/episode/trials missing")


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


@needs_sim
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


@needs_sim
def test_demo_writes_table_and_figure(capsys, tmp_path):
    out = tmp_path / "demo"
    assert main(["demo", "--planners", "straight", "--trials", "1", "--out", str(out),
                 "--no-progress"]) == 0
    printed = capsys.readouterr().out
    df = pd.read_parquet(out / "trials.parquet")
    assert len(df) == 4 and set(df.scene) == {"synthetic"}
    assert (out / "summary.csv").is_file()
    png = (out / "trajectories.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    assert "straight" in printed and "trajectories.png" in printed


@needs_sim
def test_demo_probe_reports_a_planner_that_cannot_run(monkeypatch):
    from dataclasses import replace

    from analysis.bench import BenchConfig, plan_jobs
    from analysis.demo_cli import probe
    from planners import registry

    class Broken(registry.StraightPlanner):
        def act(self, obs):
            raise ImportError("no checkpoint here")

    spec = replace(registry.PLANNERS["straight"], name="broken", build=lambda s: Broken())
    monkeypatch.setitem(registry._REGISTRY, "broken", spec)
    cfg = BenchConfig(planners=("straight", "broken"), scenes=("synthetic",),
                      trials="generated", per_scenario=1)
    jobs, _ = plan_jobs(cfg)
    by_name = {j.planner: j for j in jobs}
    assert probe(by_name["straight"]) is None
    assert probe(by_name["broken"]) == "ImportError: no checkpoint here"
