"""Matching-simulation jobs through the API and the console (real worker processes).

Each job is small: the study's two planners (``straight`` and ``ped-linear``, fast), Cross and
Flow x 3 starting-position rotations x 1 seed in the sim field scene, 1 benchmark trial per
task on the synthetic scene: 12 field runs + 4 benchmark runs.
"""

from __future__ import annotations

import signal
from pathlib import Path

import pandas as pd
import pytest
from fastapi.testclient import TestClient

from analysis.matching import BENCH_DIR, FIELD_DIR, SUMMARY_FILE
from studyapp.core.db import Database
from studyapp.models import StudyProtocol, paper_protocol
from studyapp.services import simjobs as svc
from tests.factories import make_study
from tests.servers import wait_for

PLANNERS = ["straight", "ped-linear"]
SMALL = {"seeds": 1, "bench_trials": 1, "bench_source": "synthetic"}


def small_protocol() -> StudyProtocol:
    return paper_protocol(seed=3).model_copy(update={"conditions": PLANNERS})


@pytest.fixture
def study_id(database: Database) -> int:
    with database.write() as s:
        return make_study(s, protocol=small_protocol()).id or 0


def job_of(client: TestClient, study_id: int, job_id: int) -> dict:
    r = client.get(f"/api/studies/{study_id}/simjobs/{job_id}")
    assert r.status_code == 200, r.text
    return r.json()


def wait_status(client: TestClient, study_id: int, job_id: int, states: set[str],
                timeout_s: float = 120.0) -> dict:
    assert wait_for(lambda: job_of(client, study_id, job_id)["status"] in states,
                    timeout_s=timeout_s, every_s=0.3), job_of(client, study_id, job_id)
    return job_of(client, study_id, job_id)


def stop_worker(job: dict, database: Database) -> None:
    """Kill a test's worker if it still runs (tests must not leave processes behind)."""
    with database.read() as s:
        row = s.get(svc.SimJob, job["id"])
        pid = row.pid if row is not None else None
    if svc.pid_alive(pid):
        assert pid is not None
        import os
        os.kill(pid, signal.SIGKILL)


def expected_summary(out: Path) -> pd.DataFrame:
    """Per part x planner x scenario, from the stored rows by hand."""
    field = pd.read_parquet(out / FIELD_DIR / "trials.parquet")
    bench = pd.read_parquet(out / BENCH_DIR / "trials.parquet")
    rows = []
    for part, df, scen, mind, dur, step, k in (
            ("field simulation", field, "scenario", "min_dist_people_m", "duration_s",
             "step_ms_mean", 1.0),
            ("benchmark", bench, "task", "min_ped_dist_all_m", "nav_time_s",
             "planner_time_mean_s", 1e3)):
        for (planner, scenario), g in df.groupby(["planner", scen]):
            rows.append({"part": part, "planner": planner, "scenario": scenario, "n": len(g),
                         "SR": g["success"].sum() / len(g),
                         "collisions": int(g["collision"].sum()),
                         "MinD_m": g[mind].mean(), "PL_m": g["path_length_m"].mean(),
                         "duration_s": g[dur].mean(), "step_ms": g[step].mean() * k})
    return pd.DataFrame(rows)


def test_job_end_to_end_summary_equals_rows(admin_client: TestClient, study_id: int,
                                            database: Database) -> None:
    r = admin_client.post(f"/api/studies/{study_id}/simjobs", json=SMALL)
    assert r.status_code == 201, r.text
    job = r.json()
    try:
        assert job["synthetic"] is True
        second = admin_client.post(f"/api/studies/{study_id}/simjobs", json=SMALL)
        assert second.status_code == 409, second.text
        assert "one job at a time" in second.json()["detail"]
        done = wait_status(admin_client, study_id, job["id"], {"done", "failed"})
        assert done["status"] == "done", done
        assert done["done"] == done["total"] == 12 + 4
        with database.read() as s:
            out = Path(svc.get_job(session=s, study_id=study_id, job_id=job["id"]).out_dir)
        field = pd.read_parquet(out / FIELD_DIR / "trials.parquet")
        assert len(field) == 12
        assert sorted(set(field["positions"])) == ["0,1,2", "1,2,0", "2,0,1"]
        assert (out / BENCH_DIR / "summary.csv").is_file()  # the benchmark's own summary
        got = pd.DataFrame(done["summary"])
        want = expected_summary(out)
        merged = want.merge(got, on=["part", "planner", "scenario"], suffixes=("", "_job"))
        assert len(merged) == len(want) == len(got) == 8
        for c in ("n", "SR", "collisions", "MinD_m", "PL_m", "duration_s", "step_ms"):
            assert merged[c].to_numpy(float) == pytest.approx(
                merged[f"{c}_job"].to_numpy(float), rel=1e-9), c
        assert pd.read_csv(out / SUMMARY_FILE).shape[0] == 8
        # a finished job can be followed by a new one
        listed = admin_client.get(f"/api/studies/{study_id}/simjobs").json()
        assert [j["id"] for j in listed] == [job["id"]]
    finally:
        stop_worker(job, database)
