"""analysis.ped_collisions on hand-made rows: the colliding trials, the rerun command, the
trial-by-trial comparison with a rerun, and the command on a real bench folder."""

from __future__ import annotations

import pandas as pd
import pytest

from analysis import ped_collisions
from analysis.errors import AnalysisError


def _row(trial: int, scene: str, outcome: str, *, steps: int = 50, mind: float = 1.0,
         mode: str = "offline", planner: str = "ped-nopred") -> dict:
    return {"planner": planner, "mode": mode, "perception": "perfect", "trial_id": trial,
            "scene": scene, "task": "cross", "outcome": outcome, "steps": steps,
            "success": outcome == "success", "collision": outcome == "collision",
            "timeout": outcome == "timeout", "min_ped_dist_all_m": mind,
            "min_ped_dist_m": mind, "path_length_m": 10.0, "planner_time_mean_s": 0.01,
            "job_key": f"{planner}-{mode}-{trial}"}


ROWS = pd.DataFrame([
    _row(7, "eth", "collision"), _row(3, "hotel", "collision"), _row(5, "eth", "collision"),
    _row(4, "eth", "success"), _row(9, "univ", "timeout"),
    _row(7, "eth", "success", mode="online"),  # another mode: not listed offline
])


def test_collisions_lists_the_colliding_trials_sorted_with_their_scenes():
    (c,) = ped_collisions.collisions(ROWS, mode="offline")
    assert c.trial_ids == (3, 5, 7)
    assert c.per_scene == {"eth": 2, "hotel": 1}
    assert c.rerun_command("out/x") == (
        "crowdnav bench --planners ped-nopred --modes offline --perception perfect "
        "--time-factor 6 --trial-ids 3,5,7 --out out/x")
    assert ped_collisions.collisions(ROWS, mode="online")[0].trial_ids == ()


def test_compare_flags_a_changed_outcome_step_count_or_mind():
    rerun = pd.DataFrame([
        _row(7, "eth", "collision"),  # as stored
        _row(3, "hotel", "success"),  # outcome changed
        _row(5, "eth", "collision", steps=51),  # one step later
        _row(4, "eth", "success", mind=1.0 + 1e-6),  # MinD moved by 1 micrometre
    ])
    same = ped_collisions.compare(ROWS, rerun).set_index("trial_id")["same"]
    assert same.to_dict() == {7: True, 3: False, 5: False, 4: False}
    with pytest.raises(AnalysisError, match=r"no stored row for rerun trials \[11\]"):
        ped_collisions.compare(ROWS, pd.DataFrame([_row(11, "eth", "success")]))


def test_the_command_reads_a_bench_folder_and_compares_a_rerun(tmp_path, capsys):
    stored, rerun = tmp_path / "stored", tmp_path / "rerun"
    (stored / "rows").mkdir(parents=True)
    (rerun / "rows").mkdir(parents=True)
    ROWS.to_parquet(stored / "rows" / "perfect-ped-nopred.parquet")
    ROWS[ROWS.collision].to_parquet(rerun / "rows" / "part.parquet")
    assert ped_collisions.main(["--rows", str(stored), "--against", str(rerun)]) == 0
    out = capsys.readouterr().out
    assert "ped-nopred offline/perfect: collisions 3 (eth 2, hotel 1)" in out
    assert "  trials: 3 5 7" in out
    assert "3 of 3 trials as stored" in out
    with pytest.raises(AnalysisError, match="no stored rows"):
        ped_collisions.main(["--rows", str(tmp_path / "empty")])


def test_the_recorded_controller_changes_nothing_and_records_every_step():
    """On the embedded synthetic scene (no data needed): the traced run of a job is the
    benchmark's run of it (outcome, steps, MinD), with one record per step."""
    from analysis.bench.config import BenchConfig
    from analysis.bench.jobs import plan_jobs
    from analysis.bench.runner import run_job

    config = BenchConfig(planners=("ped-nopred",), scenes=("synthetic",), trials="generated",
                         per_scenario=1)
    jobs, _ = plan_jobs(config)
    for job in jobs:
        steps, outcome, n = ped_collisions.trace_job(job)
        row = run_job(job)
        assert (outcome, n) == (row["outcome"], row["steps"])
        assert len(steps) == n and set(steps.columns) == {"free_rollouts", "all_hit",
                                                          "towards_m"}
        assert steps["free_rollouts"].between(0, 109).all()
        # a step with a free rollout is never "all hit" (a first point inside marks the rollout)
        assert not (steps["all_hit"] & (steps["free_rollouts"] > 0)).any()
