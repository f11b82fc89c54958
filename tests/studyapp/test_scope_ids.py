"""Every id a route names leads to its own study: checked across studies whose ids differ.

Seeded ids coincide (study 1, session 1, trial 1, run 1), so a lookup through the wrong table
(a robot run's id taken for a trial id, a session id for a study id, ...) still finds the
right study. Here they do not: a study without rows comes first, and the second study's run
is created before the first one's, so run 1 belongs to trial ``n + 1`` (study B) while
trial 1 belongs to study A, session 2 to study B while study 2 is A, and so on. Two accounts,
each a member of one study only, then ask for every row by every id parameter of every read
route: their own study's rows are theirs, the other study's rows do not exist for them (404,
the membership message), in the JSON API and in the console alike.
"""

from __future__ import annotations

from dataclasses import dataclass

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

from studyapp.core.db import Database
from studyapp.models import Role, StudyMemberCreate, StudyRole, utcnow
from studyapp.models.robot import RobotRun, RunState
from studyapp.services import memberships, scope, sessions
from tests.factories import ACTOR, PASSWORD, Seeded, make_experimenter, make_study, seed_study
from tests.studyapp.robot_helpers import add_robot, add_run

#: the membership check's 404 (a missing row answers the route's own 404 instead)
NOT_A_MEMBER = "not a member"

#: read routes by the id parameter they name ({id} is replaced)
ROUTES: dict[str, list[str]] = {
    "study_id": ["/api/studies/{id}", "/api/studies/{id}/versions",
                 "/api/studies/{id}/balance", "/api/studies/{id}/members",
                 "/api/studies/{id}/robot", "/api/studies/{id}/simjobs",
                 "/api/participants?study_id={id}", "/api/sessions?study_id={id}",
                 "/console/studies/{id}", "/console/studies/{id}/robot"],
    "participant_id": ["/api/participants/{id}", "/console/participants/{id}"],
    "session_id": ["/api/sessions/{id}", "/api/sessions/{id}/progress",
                   "/api/ratings?session_id={id}", "/console/sessions/{id}",
                   "/console/sessions/{id}/robot"],
    "trial_id": ["/api/trials/{id}", "/api/trials/{id}/runs", "/api/trials/{id}/log.csv"],
    "run_pk": ["/api/runs/{id}", "/api/runs/{id}/metrics", "/api/runs/{id}/bag",
               "/console/runs/{id}/live", "/console/runs/{id}/stream",
               "/console/runs/{id}/replay", "/console/runs/{id}/log.json"],
}


@dataclass
class Side:
    """One study's ids by parameter, and a client signed in as its only member."""

    ids: dict[str, int]
    client: TestClient


def _ids(seeded: Seeded, run: RobotRun, session_trials: list[int]) -> dict[str, int]:
    """Picked so that B's ids cross (see :func:`test_the_ids_cross_between_tables`)."""
    return {"study_id": seeded.study.id or 0, "participant_id": seeded.participants[-1].id or 0,
            "session_id": seeded.session.id or 0, "block_id": seeded.blocks[0].id or 0,
            "trial_id": session_trials[0], "run_pk": run.id or 0}


def _trial_ids(database: Database, seeded: Seeded) -> list[int]:
    with database.read() as s:
        detail = sessions.session_detail(session=s, session_id=seeded.session.id or 0)
    return sorted(t.id for b in detail.blocks for t in b.trials)


def _signed_in(app: FastAPI, username: str) -> TestClient:
    c = TestClient(app)
    r = c.post("/api/auth/login", json={"username": username, "password": PASSWORD})
    assert r.status_code == 200, r.text
    c.headers["X-CSRF-Token"] = r.json()["csrf_token"]
    return c


@pytest.fixture
def sides(app: FastAPI, database: Database, client: TestClient) -> dict[str, Side]:
    with database.write() as s:
        make_study(s, name="Empty study")  # study 1: no rows, so B's ids run ahead of A's
        a = seed_study(s, prefix="A")
        b = seed_study(s, prefix="B")
        # B's run first: run 1 -> a trial of B (id > 1); A's run 2 -> trial 1 of A
        run_b = add_run(s, b, run_id="run-b", trial_index=0)
        run_a = add_run(s, a, run_id="run-a", trial_index=0)
        add_robot(s, a)
        add_robot(s, b)
        for run in (run_a, run_b):  # settled: the stream sends one frame and ends
            run.state, run.outcome, run.ended_at = RunState.goal, "reached_goal", utcnow()
            s.add(run)
        s.commit()
        for name, seeded in (("ann", a), ("bob", b)):
            user = make_experimenter(s, username=name, role=Role.experimenter)
            memberships.set_member(session=s, study_id=seeded.study.id or 0, actor=ACTOR,
                                   data=StudyMemberCreate(experimenter_id=user.id or 0,
                                                          role=StudyRole.experimenter))
        run_ids = {"a": (run_a.id or 0, run_a.trial_id), "b": (run_b.id or 0, run_b.trial_id)}
    out = {"a": Side(_ids(a, run_a, _trial_ids(database, a)), _signed_in(app, "ann")),
           "b": Side(_ids(b, run_b, _trial_ids(database, b)), _signed_in(app, "bob"))}
    # the premise: no id of one study is, in another table, a row of the same study
    assert run_ids["b"][0] == 1 and run_ids["b"][1] != 1 and run_ids["a"][1] == 1
    return out


def test_the_ids_cross_between_tables(database: Database, sides: dict[str, Side]) -> None:
    """Premise of the other tests: each of B's ids, read as an id of another table, names a
    row of another study (or none), so a lookup through the wrong table shows."""
    b, a = sides["b"].ids, sides["a"].ids
    assert len(set(a.values()) | set(b.values())) > 6
    with database.read() as s:
        b_study = scope.study_id_of(s, "study_id", b["study_id"])
        for param, ident in b.items():
            assert scope.study_id_of(s, param, ident) == b_study, param
            for other in scope.ID_PARAMS:
                if other != param:
                    assert scope.study_id_of(s, other, ident) != b_study, (param, other)


@pytest.mark.parametrize("param", list(ROUTES))
def test_every_read_route_finds_its_own_study(sides: dict[str, Side], param: str) -> None:
    for me, other in (("a", "b"), ("b", "a")):
        client = sides[me].client
        for route in ROUTES[param]:
            own = client.get(route.format(id=sides[me].ids[param]))
            assert NOT_A_MEMBER not in own.text, (me, route)
            assert own.status_code == 200, (me, route, own.status_code, own.text[:300])
            theirs = client.get(route.format(id=sides[other].ids[param]))
            assert theirs.status_code == 404, (me, route, theirs.status_code)
            assert NOT_A_MEMBER in theirs.text, (me, route, theirs.text[:300])


def test_run_study_follows_the_run_trial(database: Database, sides: dict[str, Side]) -> None:
    """The scope rule itself: run 1 is B's (its trial is B's), not the study of trial 1."""
    with database.read() as s:
        assert scope.study_id_of(s, "run_pk", sides["b"].ids["run_pk"]) == \
            scope.study_id_of(s, "study_id", sides["b"].ids["study_id"])
        assert scope.study_of_entity(s, "robot_run", sides["b"].ids["run_pk"]) == \
            sides["b"].ids["study_id"]
        assert scope.study_of_entity(s, "robot_run", sides["a"].ids["run_pk"]) == \
            sides["a"].ids["study_id"]


def test_writes_by_run_id_are_refused_for_the_other_study(sides: dict[str, Side]) -> None:
    """An unsafe request naming the other study's run: 404 before anything is sent."""
    r = sides["b"].client.post(f"/api/runs/{sides['a'].ids['run_pk']}/stop")
    assert r.status_code == 404 and NOT_A_MEMBER in r.text, r.text
