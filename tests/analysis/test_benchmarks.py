"""The benchmark modules' pure parts on hand-made inputs: step-time summaries, the LiDAR
layout, the load test's request plan and the configs' validation."""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pandas as pd
import pytest

from analysis.benchmarks.speed import SpeedConfig, lidar_layout
from analysis.benchmarks.steptime import SteptimeConfig, scan_rate, summarise
from analysis.errors import AnalysisError
from planners.types import STAGES
from studyapp.benchmarks.loadtest import Job, LoadtestConfig, plan


def _steps(planner: str, scene: str, totals: list[float], **stages: list[float]) -> list[dict]:
    rows = []
    for i, total in enumerate(totals):
        row = {"planner": planner, "scene": scene, "perception": "lidar", "total_ms": total}
        for s in STAGES:
            row[f"{s}_ms"] = stages.get(s, [0.0] * len(totals))[i]
        rows.append(row)
    return rows


def test_summarise_medians_and_ratio_to_group_linear():
    rows = pd.DataFrame(
        _steps("group-linear", "eth", [1.0, 2.0, 9.0])  # median 2
        + _steps("edge-mpc", "eth", [4.0, 6.0, 5.0, 100.0],  # median 5.5
                 perception=[1.0, 1.0, 2.0, 2.0], grouping=[0.5, 0.5, 0.5, 0.5],
                 representation=[0.5, 0.5, 1.5, 1.5])
        + _steps("edge-mpc", "zara1", [3.0])  # no group-linear in zara1: ratio NaN
    )
    s = summarise(rows, ["scene"])
    assert list(zip(s.scene, s.planner, strict=True)) == [
        ("eth", "group-linear"), ("eth", "edge-mpc"), ("zara1", "edge-mpc")]
    assert s.total_ms.tolist() == [2.0, 5.5, 3.0]
    assert s.steps.tolist() == [3, 4, 1]
    assert s.ratio_to_group_linear[:2].tolist() == [1.0, 2.75]
    assert math.isnan(s.ratio_to_group_linear[2])
    assert s.perception_ms[1] == 1.5
    # scan -> pentagons: median of perception + grouping + representation = (2 + 4) / 2 ms
    assert scan_rate(rows[rows.scene == "eth"]) == pytest.approx(1e3 / 3.0)
    assert math.isnan(scan_rate(rows[rows.planner == "group-linear"]))


def test_lidar_layout_is_reproducible_and_keeps_its_distance():
    a = lidar_layout(200, seed=4, half_width_m=3.0)
    assert a.shape == (200, 2)
    assert np.hypot(a[:, 0], a[:, 1]).min() >= 1.0 and np.abs(a).max() <= 3.0
    np.testing.assert_array_equal(a, lidar_layout(200, seed=4, half_width_m=3.0))
    assert not np.array_equal(a, lidar_layout(200, seed=5, half_width_m=3.0))


def test_loadtest_plan_has_the_asked_repeats():
    unique = [Job(token=f"t{i}", body={"client_submission_id": f"c{i}", "value": i % 7 + 1})
              for i in range(90)]
    jobs = plan(unique, 100, 0.1, np.random.default_rng(3))
    counts = Counter(j.body["client_submission_id"] for j in jobs)
    assert len(jobs) == 100 and len(counts) == 90 and sum(c - 1 for c in counts.values()) == 10
    by_id = {j.body["client_submission_id"]: j for j in unique}
    assert all(j == by_id[j.body["client_submission_id"]] for j in jobs)  # exact repeats


@pytest.mark.parametrize(("make", "match"), [
    (lambda: LoadtestConfig(clients=0), "--clients must be >= 1"),
    (lambda: LoadtestConfig(duplicates=1.0), r"--duplicates in \[0, 1\)"),
    (lambda: LoadtestConfig(rate=0.0), "--rate must be > 0"),
    (lambda: LoadtestConfig(duration_s=-1.0), "--duration must be > 0"),
    (lambda: SpeedConfig(repeats=0), "repeats must be >= 1, got 0"),
    (lambda: SpeedConfig(action="reverse"), "zero, straight, not 'reverse'"),
    (lambda: SteptimeConfig(perception=("perfect", "sonar")), "not 'sonar'"),
])
def test_configs_reject_bad_values(make, match):
    with pytest.raises(AnalysisError, match=match):
        make()


def test_steptime_records_the_asked_trial_ids():
    from analysis.benchmarks.steptime import run
    from analysis.recorded import record_scene

    recs = record_scene("synthetic", "perfect", trial_ids=[7, 2, 40], max_steps=3)
    assert [r.trial_id for r in recs] == [2, 7, 40]  # in list order
    assert all(0 < len(r.observations) <= 3 for r in recs)
    spread = record_scene("synthetic", "perfect", n_trials=3, max_steps=3)
    assert [r.trial_id for r in spread] != [2, 7, 40]
    with pytest.raises(AnalysisError, match="--trial-ids is empty"):
        SteptimeConfig(trial_ids=())
    with pytest.raises(AnalysisError, match=r"--trial-ids 9999: not a trial of the scenes synth"):
        run(SteptimeConfig(planners=("group-linear",), scenes=("synthetic",),
                           perception=("perfect",), trial_ids=(2, 9999), steps=2))
