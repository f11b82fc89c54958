"""Benchmark grid: trial selection, job expansion, seeds, resume, worker-count independence."""

from __future__ import annotations

import json
from dataclasses import replace

import pandas as pd
import pytest

from analysis.bench import (
    BenchConfig,
    BenchConfigError,
    BenchJobError,
    done_keys,
    expand_jobs,
    job_seed,
    part_path,
    plan_jobs,
    run_bench,
    runner,
    select_trials,
)
from planners import registry
from planners.errors import UnknownPlannerError
from planners.sim.datasets import load_scene
from planners.sim.env import CrowdEnv, SimConfig
from planners.sim.episode import run_episode
from planners.types import BenchmarkTrial


def _trial(i: int, scene: str, task: str) -> BenchmarkTrial:
    return BenchmarkTrial(i, scene, task, (0.0, float(i)), (10.0, float(i)), 100 + i, 60, "gmpc")


@pytest.fixture
def trials() -> list[BenchmarkTrial]:
    spec = [("eth", "flow")] * 3 + [("eth", "cross")] * 2 + [("hotel", "flow")] * 2
    return [_trial(i, s, t) for i, (s, t) in enumerate(spec)]


@pytest.fixture
def perfect_only(monkeypatch) -> str:
    """A real planner (StraightPlanner) registered as running with perfect perception only."""
    spec = replace(registry.PLANNERS["straight"], name="straight-perfect",
                   perceptions=("perfect",))
    monkeypatch.setitem(registry._REGISTRY, spec.name, spec)
    return spec.name


def test_per_scenario_takes_first_n_in_order(trials):
    got = select_trials(trials, per_scenario=2)
    assert [t.trial_id for t in got] == [0, 1, 3, 4, 5, 6]
    got = select_trials(trials, per_scenario=1, scenes=("eth",), tasks=("cross",))
    assert [t.trial_id for t in got] == [3]


def test_trial_ids_pick_rows_and_unknown_id_is_an_error(trials):
    got = select_trials(trials, trial_ids=(6, 0, 4))
    assert [t.trial_id for t in got] == [0, 4, 6]  # list order, not argument order
    assert [t.trial_id for t in select_trials(trials, trial_ids=(0, 6), scenes=("eth",))] == [0]
    with pytest.raises(BenchConfigError, match=r"trial list: 7, 99 \(the list has ids 0..6\)"):
        select_trials(trials, trial_ids=(99, 7, 1))


def test_expand_skips_perceptions_a_planner_does_not_run(trials, perfect_only):
    cfg = BenchConfig(
        planners=("straight", perfect_only), scenes=("eth",), modes=("offline", "online"),
        perceptions=("perfect", "lidar"),
    )
    sel = trials[:3]
    jobs, excluded = expand_jobs(cfg, sel)
    assert excluded == [f"{perfect_only}/lidar"]
    assert len(jobs) == 2 * 2 * 3 + 1 * 2 * 3
    settings = {(j.planner, j.mode, j.perception) for j in jobs}
    assert (perfect_only, "offline", "lidar") not in settings
    assert ("straight", "online", "lidar") in settings
    assert len({j.key for j in jobs}) == len(jobs)
    # the same trial gets the same seed in every setting, a different one on another trial
    seeds = {(j.trial.trial_id, j.seed) for j in jobs}
    assert len(seeds) == 3
    assert jobs[0].seed == job_seed(0, "eth", 0) != job_seed(0, "eth", 1)
    assert job_seed(1, "eth", 0) != job_seed(0, "eth", 0)
    assert json.loads(jobs[0].config_json) == registry.PLANNERS["straight"].describe()


def test_key_depends_on_setting_not_on_code_version(trials):
    cfg = BenchConfig(planners=("straight",), scenes=("eth",))
    (a,), _ = expand_jobs(cfg, trials[:1], code_version="v1")
    (b,), _ = expand_jobs(cfg, trials[:1], code_version="v2")
    (c,), _ = expand_jobs(replace(cfg, time_factor=3.0), trials[:1])
    (d,), _ = expand_jobs(replace(cfg, seed=1), trials[:1])
    assert a.key == b.key
    assert len({a.key, c.key, d.key}) == 3


def test_config_validation():
    with pytest.raises(UnknownPlannerError, match="known planners: .*straight"):
        BenchConfig(planners=("nope",))
    with pytest.raises(BenchConfigError, match="unknown scene 'mars'"):
        BenchConfig(planners=("straight",), scenes=("mars",))
    with pytest.raises(BenchConfigError, match="use --trials generated"):
        BenchConfig(planners=("straight",), scenes=("synthetic",))
    with pytest.raises(BenchConfigError, match="per_scenario"):
        BenchConfig(planners=("straight",), per_scenario=0)
    with pytest.raises(BenchConfigError, match="unknown mode"):
        BenchConfig(planners=("straight",), modes=("offline", "replay"))
    cfg = BenchConfig(planners=["straight"], scenes=["eth"], trial_ids=[3, 1])
    assert cfg.planners == ("straight",) and cfg.trial_ids == (3, 1)


def _synthetic(tmp_path, **kw) -> BenchConfig:
    base = dict(planners=("straight",), scenes=("synthetic",), trials="generated",
                per_scenario=1, out=str(tmp_path / "b"))
    return BenchConfig(**{**base, **kw})


def test_run_writes_rows_and_resumes(tmp_path):
    cfg = _synthetic(tmp_path)
    first = run_bench(cfg, progress=False)
    df = pd.read_parquet(cfg.out_dir / "trials.parquet")
    assert first.n_run == first.n_jobs == len(df) == 2  # one trial per task
    assert set(df.task) == {"flow", "cross"}
    assert {"success", "collision", "timeout", "min_ped_dist_m", "path_length_m",
            "planner_time_mean_s", "trial_id", "start_frame", "time_limit_steps",
            "planner_config", "seed", "code_version"} <= set(df.columns)
    assert (df.seed == [job_seed(0, s, i) for s, i in zip(df.scene, df.trial_id,
                                                            strict=True)]).all()
    assert json.loads(df.planner_config[0])["name"] == "straight"
    assert df.code_version[0]

    notes: list[str] = []
    second = run_bench(cfg, progress=False, log=notes.append)
    assert second.n_run == 0 and second.n_skipped == first.n_jobs
    assert any("resuming" in n for n in notes)
    pd.testing.assert_frame_equal(pd.read_parquet(cfg.out_dir / "trials.parquet"), df)

    gone = df.job_key[1]
    kept = part_path(cfg.out, df.job_key[0])
    before = kept.stat().st_mtime_ns
    part_path(cfg.out, gone).unlink()
    third = run_bench(cfg, progress=False)
    assert third.n_run == 1
    assert part_path(cfg.out, gone).exists() and kept.stat().st_mtime_ns == before
    again = pd.read_parquet(cfg.out_dir / "trials.parquet")
    timing = ["code_version"] + [c for c in df.columns if c.endswith("_time_mean_s")
                                 or c.startswith(("planner_time", "act_wall"))]
    pd.testing.assert_frame_equal(again.drop(columns=timing), df.drop(columns=timing))
    # without trials.parquet the table is rebuilt from the parts alone
    (cfg.out_dir / "trials.parquet").unlink()
    rebuilt = run_bench(cfg, progress=False)
    assert rebuilt.n_run == 0
    pd.testing.assert_frame_equal(rebuilt.trials, again)


def test_results_do_not_depend_on_worker_count(tmp_path):
    one = run_bench(_synthetic(tmp_path, out=str(tmp_path / "w1"), modes=("online",)),
                    progress=False).trials
    two = run_bench(_synthetic(tmp_path, out=str(tmp_path / "w2"), modes=("online",),
                               workers=2), progress=False).trials
    cols = ["job_key", "seed", "success", "collision", "timeout", "min_ped_dist_m",
            "path_length_m", "steps"]
    pd.testing.assert_frame_equal(one[cols], two[cols])


def test_job_failure_names_the_job(trials, tmp_path, monkeypatch):
    cfg = BenchConfig(planners=("straight",), scenes=("eth",), out=str(tmp_path / "f"))
    jobs = expand_jobs(cfg, trials[:1])

    def broken(job):
        raise RuntimeError("boom")

    monkeypatch.setattr(runner, "run_job", broken)
    with pytest.raises(BenchJobError, match="straight offline/perfect on eth flow trial 0"):
        run_bench(cfg, progress=False, jobs=jobs)


def test_pool_failure_keeps_finished_jobs_and_rerun_completes(tmp_path, monkeypatch):
    cfg = _synthetic(tmp_path, per_scenario=3, workers=2)
    jobs = plan_jobs(cfg)
    bad = jobs[0][-1].key  # the last job fails: the ones before it finish first
    real = runner.run_job

    def flaky(job):
        if job.key == bad:
            raise RuntimeError("boom")
        return real(job)

    monkeypatch.setattr(runner, "run_job", flaky)  # the forked workers inherit it
    with pytest.raises(BenchJobError, match="boom"):
        run_bench(cfg, progress=False, jobs=jobs)
    stored = done_keys(cfg.out)
    n = len(jobs[0])
    # the bad job starts only once all but (at most) one of the others have finished
    assert bad not in stored and n - 2 <= len(stored) <= n - 1
    monkeypatch.setattr(runner, "run_job", real)
    again = run_bench(cfg, progress=False, jobs=jobs)
    assert again.n_run == len(jobs[0]) - len(stored) and len(again.trials) == len(jobs[0])


def test_row_is_the_trial_fields_plus_the_episode_metrics(tmp_path):
    """The stored row's metric columns are ``TrialMetrics.as_row()`` of the same episode."""
    cfg = _synthetic(tmp_path, modes=("online",))
    (job, *_), _ = plan_jobs(cfg)
    row = runner.run_job(job)
    planner = registry.make_planner("straight")
    env = CrowdEnv(load_scene("synthetic", None, seed=0),
                   SimConfig(mode="online", perception="perfect", kinematics=planner.kinematics))
    metrics = run_episode(env, planner, job.trial, seed=job.seed).metrics.as_row()
    timing = {k for k in metrics if k.endswith("_s") and "time" in k or k.startswith("act_wall")}
    assert {k: row[k] for k in metrics if k not in timing} == {
        k: v for k, v in metrics.items() if k not in timing}
    assert (row["planner"], row["mode"], row["perception"]) == ("straight", "online", "perfect")
    assert (row["start_x_m"], row["start_y_m"]) == job.trial.start_m
    assert row["job_key"] == job.key and row["seed"] == job_seed(0, "synthetic", job.trial.trial_id)
    assert row["nav_time_s"] == pytest.approx(row["steps"] * 0.1)


def test_a_data_error_in_a_worker_process_reaches_the_caller_whole(tmp_path, monkeypatch):
    """A worker's DataFileError pickles back with its path and line (it used to break the
    pool: its __init__ takes more than the message, so unpickling it failed in the parent)."""
    import pickle

    from planners.errors import BagFileError, DataFileError, RequestFieldError

    for err in (DataFileError("a/b.txt", "bad row", line=7), BagFileError("r.mcap", "cut")):
        back = pickle.loads(pickle.dumps(err))
        assert (type(back), str(back), back.path, back.line) == (
            type(err), str(err), err.path, err.line)
    back = pickle.loads(pickle.dumps(RequestFieldError("planner", "unknown")))
    assert (back.field, str(back)) == ("planner", "unknown")

    cfg = _synthetic(tmp_path, per_scenario=2, workers=2)
    jobs = plan_jobs(cfg)

    def missing(job):
        raise DataFileError("/data/seq_eth/obsmat.txt", "file not found", line=3)

    monkeypatch.setattr(runner, "run_job", missing)  # the forked workers inherit it
    with pytest.raises((BenchJobError, DataFileError), match=r"obsmat.txt:3: file not found"):
        run_bench(cfg, progress=False, jobs=jobs)


def test_pack_and_unpack_keep_every_row_and_resume_skips_them(tmp_path):
    from analysis.bench import store

    cfg = _synthetic(tmp_path, planners=("straight", "ped-nopred"), per_scenario=2,
                     modes=("offline", "online"))
    first = run_bench(replace(cfg, planners=("straight",)), progress=False)
    packed = tmp_path / "packed"
    assert [p.name for p in store.pack(cfg.out, packed)] == ["perfect-straight.parquet"]
    assert store.pack(cfg.out, packed) == []  # nothing new: nothing rewritten
    run_bench(cfg, progress=False)  # adds ped-nopred
    assert [p.name for p in store.pack(cfg.out, packed)] == ["perfect-ped-nopred.parquet"]
    every = store.read_parts(cfg.out).sort_values("job_key").reset_index(drop=True)
    assert len(every) == 2 * first.n_jobs == 16
    pd.testing.assert_frame_equal(
        store.read_parts(packed).sort_values("job_key").reset_index(drop=True), every)
    # a fresh run folder refilled from the packed files: the same rows, and a run skips them
    fresh = tmp_path / "fresh"
    assert store.unpack(packed, fresh) == 16 and store.unpack(packed, fresh) == 0
    again = run_bench(replace(cfg, out=str(fresh)), progress=False)
    assert again.n_run == 0 and len(again.trials) == 16
