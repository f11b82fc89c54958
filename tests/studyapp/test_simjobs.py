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
from sqlmodel import select

from analysis.matching import BENCH_DIR, FIELD_DIR, SUMMARY_FILE
from studyapp.core.db import Database
from studyapp.models import (
    Experimenter,
    StudyMemberCreate,
    StudyProtocol,
    StudyRole,
    paper_protocol,
    utcnow,
)
from studyapp.models.simjobs import SimJob, SimJobStatus
from studyapp.services import memberships, studies
from studyapp.services import simjobs as svc
from tests.factories import Console, login, make_study
from tests.servers import wait_for

PLANNERS = ["straight", "ped-linear"]
SMALL = {"seeds": 1, "bench_trials": 1, "bench_source": "synthetic"}


def small_protocol() -> StudyProtocol:
    return paper_protocol(seed=3).model_copy(update={"conditions": PLANNERS})


def field_runs(seeds: int) -> int:
    """Field runs of a job on :func:`small_protocol`: planners x the assignments of the groups
    its schedule uses (the design service's, 3 in cross and 6 in flow for seed 3) x seeds."""
    from studyapp.services.design import planned_assignments

    per_planner = sum(len(a) for a in planned_assignments(small_protocol()).values())
    assert per_planner == 3 + 6  # by hand from the schedule of seed 3 (not only the rotations)
    return len(PLANNERS) * per_planner * seeds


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


def _pid(database: Database, job_id: int) -> int | None:
    with database.read() as s:
        row = s.get(SimJob, job_id)
        return row.pid if row is not None else None


def stop_worker(job: dict, database: Database) -> None:
    """Kill a test's worker if it still runs (tests must not leave processes behind)."""
    with database.read() as s:
        row = s.get(SimJob, job["id"])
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
            ("field simulation", field, "scenario", "min_dist_true_people_m", "duration_s",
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
        assert job["synthetic"] is True and job["camera"] is False  # the default
        second = admin_client.post(f"/api/studies/{study_id}/simjobs", json=SMALL)
        assert second.status_code == 409, second.text
        assert "one job at a time" in second.json()["detail"]
        done = wait_status(admin_client, study_id, job["id"], {"done", "failed"})
        assert done["status"] == "done", done
        assert done["done"] == done["total"] == field_runs(1) + 4
        with database.read() as s:
            out = Path(svc.get_job(session=s, study_id=study_id, job_id=job["id"]).out_dir)
        field = pd.read_parquet(out / FIELD_DIR / "trials.parquet")
        assert len(field) == field_runs(1)
        # cross runs the 3 rotations, flow all 6 assignments (its schedule's start permutations)
        assert sorted(set(field["positions"])) == ["0,1,2", "0,2,1", "1,0,2", "1,2,0", "2,0,1",
                                                   "2,1,0"]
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


def test_cancel_stops_the_worker_and_keeps_partial_results(
        admin_client: TestClient, study_id: int, database: Database) -> None:
    r = admin_client.post(f"/api/studies/{study_id}/simjobs",
                          json={**SMALL, "seeds": 10})  # 180 field runs: minutes in all
    assert r.status_code == 201, r.text
    job = r.json()
    try:
        assert wait_for(lambda: job_of(admin_client, study_id, job["id"])["done"] >= 2,
                        timeout_s=90, every_s=0.3)
        with database.read() as s:
            row = svc.get_job(session=s, study_id=study_id, job_id=job["id"])
            pid, out = row.pid, Path(row.out_dir)
        assert svc.pid_alive(pid)
        c = admin_client.post(f"/api/studies/{study_id}/simjobs/{job['id']}/cancel")
        assert c.status_code == 200, c.text
        assert c.json()["cancel_requested"] is True
        ended = wait_status(admin_client, study_id, job["id"], {"cancelled", "failed"}, 30)
        assert ended["status"] == "cancelled", f"{ended['status']}: {ended['message']} / " \
            f"{ended.get('error')}"
        assert wait_for(lambda: not svc.pid_alive(pid), timeout_s=10)
        assert 2 <= ended["done"] < ended["total"] == field_runs(10) + 4
        field = pd.read_parquet(out / FIELD_DIR / "trials.parquet")  # partial, summarised
        assert len(field) == ended["done"]
        assert sum(r["n"] for r in ended["summary"]) == len(field)
        again = admin_client.post(f"/api/studies/{study_id}/simjobs/{job['id']}/cancel")
        assert again.status_code == 409
    finally:
        stop_worker(job, database)


def test_unknown_job_and_other_study_404(admin_client: TestClient, study_id: int,
                                         database: Database) -> None:
    with database.write() as s:
        other = make_study(s, protocol=small_protocol(), name="Other").id
    assert admin_client.get(f"/api/studies/{study_id}/simjobs/999").status_code == 404
    with database.write() as s:
        key = studies.get_study(session=s, study_id=study_id).key
        job = SimJob(study_id=study_id, study_key=key, status=SimJobStatus.done,
                     created_at=utcnow())
        s.add(job)
        s.commit()
        s.refresh(job)
    assert admin_client.get(f"/api/studies/{study_id}/simjobs/{job.id}").status_code == 200
    assert admin_client.get(f"/api/studies/{other}/simjobs/{job.id}").status_code == 404
    bad = admin_client.post(f"/api/studies/{study_id}/simjobs", json={"seeds": 0})
    assert bad.status_code == 422 and bad.json()["detail"][0]["loc"] == ["body", "seeds"]


def test_console_section_start_409_and_observer(console: Console, anon: TestClient,
                                                database: Database) -> None:
    with database.write() as s:
        study = make_study(s, protocol=small_protocol())
        sid = study.id or 0
        for name, role in (("exp", StudyRole.experimenter), ("obs", StudyRole.observer)):
            user = s.exec(select(Experimenter).where(Experimenter.username == name)).one()
            memberships.set_member(session=s, study_id=sid, actor="test",
                                   data=StudyMemberCreate(experimenter_id=user.id or 0,
                                                          role=role))
    page = console.get(f"/console/studies/{sid}")
    assert page.status_code == 200, page.text
    assert 'id="simjobs"' in page.text and 'id="simjob-form"' in page.text
    assert 'id="simjobs-none"' in page.text
    assert 'id="simjob_camera"' in page.text
    r = console.post(f"/console/studies/{sid}/simjobs", {**{k: str(v) for k, v in SMALL.items()},
                                                         "seeds": "3", "camera": "on"})
    assert r.status_code == 303, r.text
    with database.read() as s:
        job = svc.list_jobs(session=s, study_id=sid)[0]
        # the ticked box reaches the job and the simulation it runs
        assert job.camera is True
        assert svc.matching_config(job, studies.get_study(session=s, study_id=sid)).camera
    try:
        second = console.post(f"/console/studies/{sid}/simjobs",
                              {k: str(v) for k, v in SMALL.items()})
        assert second.status_code == 409
        assert 'id="error-simjob"' in second.text and "one job at a time" in second.text
        panel = console.get(f"/console/studies/{sid}/simjobs/panel")
        assert panel.status_code == 200
        assert f'id="simjob-{job.id}"' in panel.text and 'id="simjob-cancel"' in panel.text
        assert "camera tracker" in panel.text
        assert wait_for(lambda: svc.pid_alive(_pid(database, job.id or 0)), timeout_s=30)
        pid = _pid(database, job.id or 0)
        c = console.post(f"/console/studies/{sid}/simjobs/{job.id}/cancel")
        assert c.status_code == 303
        cancelled = wait_for(lambda: "cancelled" in console.get(
            f"/console/studies/{sid}/simjobs/panel").text, timeout_s=30, every_s=0.3)
        with database.read() as s:  # what the job says when it did not end cancelled
            row = s.get(SimJob, job.id)
        assert cancelled, (row, svc.pid_alive(pid))
        assert wait_for(lambda: not svc.pid_alive(pid), timeout_s=10)  # the worker ended
    finally:
        stop_worker({"id": job.id}, database)
    # the observer sees the jobs, not the form or the buttons, and cannot start
    console.client.post("/logout", data={"csrf_token": console.csrf})
    obs = login(anon, "obs")
    page = obs.get(f"/console/studies/{sid}")
    assert f'id="simjob-{job.id}"' in page.text and 'id="simjob-form"' not in page.text
    assert obs.post(f"/console/studies/{sid}/simjobs", {"seeds": "1"}).status_code == 403
    assert obs.post(f"/console/studies/{sid}/simjobs/{job.id}/cancel").status_code == 403


def test_api_membership_observer_reads_non_member_404(app, study_id: int,
                                                      database: Database) -> None:
    from studyapp.models import Role
    from tests.factories import PASSWORD, make_experimenter

    with database.write() as s:
        bob = make_experimenter(s, username="bob", role=Role.experimenter)
        make_experimenter(s, username="carol", role=Role.experimenter)
        memberships.set_member(session=s, study_id=study_id, actor="test",
                               data=StudyMemberCreate(experimenter_id=bob.id or 0,
                                                      role=StudyRole.observer))
    for name, read, write in (("bob", 200, 403), ("carol", 404, 404)):
        with TestClient(app) as c:
            r = c.post("/api/auth/login", json={"username": name, "password": PASSWORD})
            c.headers["X-CSRF-Token"] = r.json()["csrf_token"]
            assert c.get(f"/api/studies/{study_id}/simjobs").status_code == read, name
            assert c.post(f"/api/studies/{study_id}/simjobs",
                          json=SMALL).status_code == write, name
    with database.read() as s:
        assert svc.list_jobs(session=s, study_id=study_id) == []  # nothing was started
