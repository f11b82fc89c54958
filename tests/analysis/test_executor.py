"""The bench executors: Dask gives the local executor's rows, survives a killed worker, ships
files to its workers; parameter sweeps (docs/scale-out.md)."""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from pathlib import Path

import distributed
import pandas as pd
import pytest

from analysis.bench import BenchConfig, BenchConfigError, done_keys, run_bench
from analysis.bench.config import parse_sweep
from analysis.bench.executor import PLUGIN_NAME, shipped_files
from analysis.bench.jobs import plan_jobs
from crowdnav.cli import main

# the per-step wall-clock columns; everything else must be identical between executors
TIMING = ("planner_time_mean_s", "planner_time_p50_s", "planner_time_p95_s", "act_wall_mean_s",
          "perception_time_mean_s", "grouping_time_mean_s", "representation_time_mean_s",
          "prediction_time_mean_s", "mpc_time_mean_s")


def grid(out: Path, **kw: object) -> BenchConfig:
    """2 planners x the synthetic scene's first 3 flow trials x offline/perfect."""
    base: dict[str, object] = dict(planners=("straight", "group-linear"), scenes=("synthetic",),
                                   tasks=("flow",), trials="generated", per_scenario=3,
                                   out=str(out))
    return BenchConfig(**{**base, **kw})  # type: ignore[arg-type]


def comparable(df: pd.DataFrame) -> pd.DataFrame:
    return df.drop(columns=[*TIMING, "code_version"]).reset_index(drop=True)


@pytest.fixture(scope="module")
def local_rows(tmp_path_factory: pytest.TempPathFactory) -> pd.DataFrame:
    out = tmp_path_factory.mktemp("local")
    return run_bench(grid(out), progress=False).trials


@pytest.fixture
def cluster():
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as c, distributed.Client(c) as client:
        yield c, client


def test_local_dask_cluster_gives_the_local_rows(local_rows, tmp_path):
    """No --address: run_bench starts its own 2-worker cluster; same seeds, same metrics."""
    result = run_bench(grid(tmp_path / "d", executor="dask", workers=2), progress=False)
    assert result.n_run == len(local_rows) == 6
    pd.testing.assert_frame_equal(comparable(result.trials), comparable(local_rows))
    assert result.trials["planner_time_mean_s"].gt(0).all()  # timings were measured there


def test_killing_a_worker_mid_run_completes_the_grid_once(local_rows, tmp_path, cluster):
    c, client = cluster
    cfg = grid(tmp_path / "k", executor="dask", address=c.scheduler_address)
    n = len(plan_jobs(cfg)[0])
    box: dict[str, object] = {}
    runner = threading.Thread(target=lambda: box.update(r=run_bench(cfg, progress=False)))
    runner.start()
    deadline = time.monotonic() + 120
    victim = None
    while victim is None and time.monotonic() < deadline:  # a worker busy with a job
        busy = [w for w, keys in client.processing().items()
                if any(str(k).startswith("bench-") for k in keys)]
        if busy and done_keys(cfg.out):
            victim = busy[0]
        time.sleep(0.05)
    assert victim is not None, "no job was running on a worker after the first result"
    stored_before = len(done_keys(cfg.out))
    pid = client.run(os.getpid, workers=[victim])[victim]
    os.kill(pid, signal.SIGKILL)  # its nanny starts a new worker process
    runner.join(timeout=300)
    assert not runner.is_alive()
    result = box["r"]
    assert stored_before < n  # the kill came mid-run
    assert result.n_run == n and len(result.trials) == n  # type: ignore[attr-defined]
    assert result.trials["job_key"].is_unique  # type: ignore[attr-defined]
    assert len(list((cfg.out_dir / "rows").glob("*.parquet"))) == n
    pd.testing.assert_frame_equal(comparable(result.trials), comparable(local_rows))  # type: ignore[attr-defined]


def test_resume_on_the_cluster_runs_only_what_is_missing(local_rows, tmp_path, cluster):
    c, _ = cluster
    cfg = grid(tmp_path / "r", executor="dask", address=c.scheduler_address)
    first = run_bench(cfg, progress=False)
    gone = first.trials["job_key"].iloc[[1, 4]].tolist()
    for key in gone:
        (cfg.out_dir / "rows" / f"{key}.parquet").unlink()
    again = run_bench(cfg, progress=False)
    assert (again.n_run, again.n_skipped) == (2, 4)
    pd.testing.assert_frame_equal(comparable(again.trials), comparable(local_rows))


def test_shipped_files_reach_every_worker_also_a_restarted_one(tmp_path, cluster):
    from analysis.bench.dask_plugin import ShippedFiles

    _, client = cluster
    root = tmp_path / "sgan"
    (root / "sgan-models").mkdir(parents=True)
    (root / "sgan-models" / "eth_8_model.pt").write_bytes(b"\x00\x01weights")
    (root / "PROVENANCE.md").write_text("test tree\n")
    files = shipped_files(root)
    assert files == {"PROVENANCE.md": b"test tree\n", "sgan-models/eth_8_model.pt":
                     b"\x00\x01weights"}
    client.register_plugin(ShippedFiles({"CROWDNAV_TEST_SHIPPED": files}), name=PLUGIN_NAME)

    def listing() -> dict[str, bytes]:
        return shipped_files(Path(os.environ["CROWDNAV_TEST_SHIPPED"]))

    seen = client.run(listing)
    assert len(seen) == 2 and all(v == files for v in seen.values())
    client.restart()  # fresh worker processes: the scheduler runs the plugin on them again
    assert all(v == files for v in client.run(listing).values())


# --------------------------------------------------------------------------- sweeps


def test_parse_sweep():
    assert parse_sweep("edge-mpc.edge_offset_m=0.5,1,1.5") == (
        "edge-mpc.edge_offset_m", (0.5, 1, 1.5))
    assert parse_sweep("kinematics=holonomic,unicycle") == (
        "kinematics", ("holonomic", "unicycle"))
    for bad in ("horizon", "=1,2", "horizon=", "horizon=1,,2", "horizon=1,1"):
        with pytest.raises(BenchConfigError, match="--sweep"):
            parse_sweep(bad)


def test_sweep_runs_every_combination_and_stores_it(tmp_path):
    cfg = grid(tmp_path / "s", planners=("straight", "group-linear"), per_scenario=2,
               sweep=(("straight.v_max_mps", (1.0, 1.5)), ("horizon", (6, 8))))
    jobs, _ = plan_jobs(cfg)
    # straight: 2 speeds (it has no horizon); group-linear: 2 horizons; x 2 trials each
    assert len(jobs) == 8 and len({j.key for j in jobs}) == 8
    combos = {(j.planner, j.sweep_json) for j in jobs}
    assert combos == {("straight", '{"v_max_mps": 1.0}'), ("straight", '{"v_max_mps": 1.5}'),
                      ("group-linear", '{"horizon": 6}'), ("group-linear", '{"horizon": 8}')}
    for j in jobs:  # the resolved config carries the combination
        assert json.loads(j.config_json).items() >= dict(j.overrides).items()
    straight = grid(tmp_path / "s2", planners=("straight",), per_scenario=2,
                    sweep=(("straight.v_max_mps", (1.0, 1.5)),))
    df = run_bench(straight, progress=False).trials
    assert set(df["sweep"]) == {'{"v_max_mps": 1.0}', '{"v_max_mps": 1.5}'}
    # straight drives at the goal at full speed: metres per 0.1 s step = v_max x 0.1 s
    # (the last step may be cut short at the goal or at a collision)
    per_step = df["path_length_m"] / df["steps"]
    speed = df["sweep"].map(lambda j: json.loads(j)["v_max_mps"])
    assert (per_step / (speed * 0.1)).between(0.95, 1.0 + 1e-9).all(), per_step


def test_sweep_errors_name_the_key(tmp_path):
    with pytest.raises(BenchConfigError, match="--sweep nonsense_m: no planner"):
        plan_jobs(grid(tmp_path / "e", sweep=(("nonsense_m", (1, 2)),)))
    with pytest.raises(BenchConfigError, match="planner edge-mpc is not in --planners"):
        plan_jobs(grid(tmp_path / "e", sweep=(("edge-mpc.horizon", (4,)),)))
    with pytest.raises(BenchConfigError, match="group-linear refuses"):
        plan_jobs(grid(tmp_path / "e", sweep=(("group-linear.edge_offset_m", (-1.0,)),)))
    with pytest.raises(BenchConfigError, match="lists a key twice"):
        grid(tmp_path / "e", sweep=(("horizon", (4,)), ("horizon", (6,))))
    with pytest.raises(BenchConfigError, match="--address needs --executor dask"):
        grid(tmp_path / "e", address="tcp://127.0.0.1:1")


def test_cli_sweep_and_bad_sweep(capsys, tmp_path):
    out = tmp_path / "cli"
    code = main(["bench", "--planners", "straight", "--scenes", "synthetic", "--trials",
                 "generated", "--tasks", "flow", "--per-scenario", "1", "--no-progress",
                 "--sweep", "v_max_mps=1.0,1.5", "--out", str(out)])
    assert code == 0
    df = pd.read_parquet(out / "trials.parquet")
    assert sorted(df["sweep"]) == ['{"v_max_mps": 1.0}', '{"v_max_mps": 1.5}']
    summary = pd.read_csv(out / "summary.csv")
    assert len(summary) == 2  # one summary row per combination
    with pytest.raises(SystemExit):
        main(["bench", "--planners", "straight", "--sweep", "v_max_mps"])
    assert "expected key=v1,v2" in capsys.readouterr().err
