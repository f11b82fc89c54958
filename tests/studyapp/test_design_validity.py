"""Issue 11, design validity: balance in one session, rating gate, Start/End, attempts, ending
and reopening sessions, registration POST-redirect-GET, planner names and sizes, demographics."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from studyapp.core.db import Database
from studyapp.errors import Conflict, Invalid
from studyapp.models import (
    MAX_TRIALS_PER_SESSION,
    Participant,
    ParticipantCreate,
    SessionStatus,
    SessionUpdate,
    StudyCreate,
    StudyProtocol,
    TrialStatus,
    TrialUpdate,
    paper_protocol,
)
from studyapp.schedule import balance_report, paper_schedule
from studyapp.services import attempts, design, participants, ratings, sessions, studies
from tests.factories import ACTOR, PAPER_FORM, Seeded, end_all_trials


# --------------------------------------------------------------------------- balance
def test_one_session_of_the_paper_design_is_balanced() -> None:
    """All 6 walk together: the two scenarios run the planners in opposite orders (ABBA)."""
    plan = paper_schedule(session_index=0, seed=7)
    blocks = [b.condition for b in plan.blocks]
    assert blocks[0] == blocks[3] and blocks[1] == blocks[2] and blocks[0] != blocks[1]
    assert balance_report(plan.orders.values()).balanced
    assert design.planned_balance(paper_protocol(seed=7)).balanced  # 1 session planned


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5])
def test_default_design_is_balanced_for_any_number_of_sessions(n: int) -> None:
    proto = paper_protocol(seed=3).model_copy(update={"sessions_planned": n})
    assert design.planned_balance(proto).balanced


def test_scenario_order_and_per_scenario_order_alternate_across_sessions() -> None:
    s0, s1 = (paper_schedule(session_index=i, seed=11) for i in range(2))
    assert s0.scenarios == s1.scenarios[::-1]  # the scenario run first alternates
    for sc in ("cross", "flow"):  # over two sessions each scenario sees both orders
        assert s0.orders[sc] == s1.orders[sc][::-1]


def test_between_sessions_with_one_session_is_unbalanced() -> None:
    proto = paper_protocol(seed=7).model_copy(update={"flip": "between_sessions"})
    rep = design.planned_balance(proto)
    assert not rep.balanced and rep.sessions_to_balance == 2
    assert design.planned_balance(proto, n_sessions=2).balanced


def test_console_warns_before_an_unbalanced_session_and_never_says_complete(console) -> None:
    r = console.post("/console/studies", PAPER_FORM | {"flip": "between_sessions"})
    study = r.headers["location"]
    for _ in range(6):
        console.register(study)
    page = console.get(f"{study}/sessions/new")
    assert page.context["page"].balance_warning
    assert 'id="balance-warning"' in page.text and "first in 2 of 2" in page.text
    groups = {f"group_{pid}": str(i // 2)
              for i, (pid, _c) in enumerate(page.context["page"].participants)}
    r = console.post(f"{study}/sessions", {"session_date": "2026-12-13", **groups})
    assert r.status_code == 422 and "start_unbalanced" in r.context["page"].errors
    r = console.post(f"{study}/sessions", {"session_date": "2026-12-13", **groups,
                                            "start_unbalanced": "yes"})
    assert r.status_code == 303
    session = r.headers["location"]
    console.mark_all(session)
    rows = console.get(session).context["page"].progress.rows
    assert rows  # ratings of the 6 participants still expected: not complete yet
    st = console.get(study).context["page"].status
    assert not st.complete and st.label == "in progress"


def test_complete_but_unbalanced_study_says_what_is_missing(database: Database) -> None:
    from studyapp.web import views

    proto = paper_protocol(seed=7).model_copy(update={"flip": "between_sessions"})
    with database.write() as s:
        from tests.factories import seed_study

        seeded = seed_study(s, protocol=proto)
        end_all_trials(s, seeded.session.id or 0)
        for i, token in enumerate(seeded.tokens):
            for b in seeded.blocks:
                ratings.submit_block_ratings(session=s, token=token, block_id=b.id,
                                             values={"naturalness": 4, "comfort": 4},
                                             client_submission_id=f"bal-{i}-{b.id:04d}")
        rows = views.session_rows(session=s, study=seeded.study)
        st = views.study_status(rows, sessions.balance(session=s, study_id=seeded.study.id))
    assert st.complete
    assert st.label.startswith("complete, unbalanced: ") and "first in 2 of 2" in st.label
    assert "study complete" not in st.label


# --------------------------------------------------------------------------- rating gate
def test_rating_before_the_trials_end_or_after_the_session_is_409(
    seeded: Seeded, database: Database, client
) -> None:
    token, block = seeded.tokens[0], seeded.blocks[0].id
    url = f"/api/p/{token}/blocks/{block}/ratings"
    body = {"values": {"naturalness": 4, "comfort": 4}, "client_submission_id": "gate-0001"}
    r = client.post(url, json=body)
    assert r.status_code == 409 and "rate after the robot's runs" in r.text
    with database.write() as s:
        end_all_trials(s, seeded.session.id or 0)
        sessions.update_session(session=s, session_id=seeded.session.id or 0, actor=ACTOR,
                                data=SessionUpdate(status=SessionStatus.completed, reason="done"))
    r = client.post(url, json=body)
    assert r.status_code == 409 and "session is over" in r.text
    with database.read() as s:
        assert ratings.list_ratings(session=s) == []


def test_rating_form_says_rate_after_the_robots_runs(console) -> None:
    study = console.create_paper_study()
    links = [console.register(study)[1] for _ in range(6)]
    console.start_session(study)
    r = console.client.get(links[0])
    assert "rate after the robot&#39;s runs" in r.text or "rate after the robot's runs" in r.text


# --------------------------------------------------------------------------- trials
def test_start_and_end_record_times_outcome_and_attempts(seeded: Seeded,
                                                         database: Database) -> None:
    with database.write() as s:
        tid = sessions.session_detail(session=s, session_id=seeded.session.id or 0
                                      ).blocks[0].trials[0].id
        t = sessions.mark_trial(session=s, trial_id=tid, actor=ACTOR,
                                data=TrialUpdate(status=TrialStatus.running))
        started = t.started_at
        assert started is not None and t.ended_at is None
        t = sessions.record_trial_outcome(session=s, trial_id=tid, status=TrialStatus.aborted,
                                          outcome="intervention", notes="stepped in",
                                          reason="", actor=ACTOR)
        assert t.ended_at is not None and t.ended_at >= started
        # re-run: a new attempt; the first keeps its outcome and notes
        t = sessions.mark_trial(session=s, trial_id=tid, actor=ACTOR,
                                data=TrialUpdate(status=TrialStatus.running))
        assert t.outcome is None and t.started_at is not None and t.started_at >= started
        sessions.record_trial_outcome(session=s, trial_id=tid, status=TrialStatus.completed,
                                      outcome="reached_goal", notes="", reason="", actor=ACTOR)
        rows = attempts.list_attempts(session=s, trial_ids=[tid])
    assert [(a.attempt, a.status, a.outcome, a.notes) for a in rows] == [
        (1, "aborted", "intervention", "stepped in"), (2, "completed", "reached_goal", "")]
    assert rows[0].started_at == started


def test_console_start_end_and_rerun(console) -> None:
    study = console.create_paper_study()
    for _ in range(6):
        console.register(study)
    session = console.start_session(study)
    row = console.get(session).context["page"].next_trial
    assert f'action="/console/trials/{row.trial_id}/start"' in console.get(session).text
    assert console.post(f"/console/trials/{row.trial_id}/start").status_code == 303
    page = console.get(session).context["page"]
    assert page.rows[0].status == "running" and "End trial 1" in console.get(session).text
    r = console.post(f"/console/trials/{row.trial_id}/mark", {"status": "completed"})
    assert r.status_code == 422  # End needs an outcome
    r = console.post(f"/console/trials/{row.trial_id}/mark",
                     {"status": "aborted", "outcome": "collision", "notes": "bumped"})
    assert r.status_code == 303
    text = console.get(session).text
    assert "Re-run trial 1 (new attempt)" in text


# --------------------------------------------------------------------------- sessions
def test_ending_with_unmarked_trials_needs_confirmation_and_admin_reopens(
    seeded: Seeded, database: Database
) -> None:
    sid = seeded.session.id or 0
    with database.write() as s:
        sessions.mark_trial(session=s, trial_id=seeded_trial(s, sid), actor=ACTOR,
                            data=TrialUpdate(status=TrialStatus.running))
        with pytest.raises(Conflict, match="not marked"):
            sessions.update_session(session=s, session_id=sid, actor=ACTOR, data=SessionUpdate(
                status=SessionStatus.aborted, reason="rain"))
        with pytest.raises(Invalid, match="reason"):
            sessions.update_session(session=s, session_id=sid, actor=ACTOR, data=SessionUpdate(
                status=SessionStatus.aborted, confirm_unmarked=True))
        sessions.update_session(session=s, session_id=sid, actor=ACTOR, data=SessionUpdate(
            status=SessionStatus.aborted, reason="rain", confirm_unmarked=True))
        with pytest.raises(Invalid, match="reason"):
            sessions.reopen_session(session=s, session_id=sid, reason=" ", actor=ACTOR)
        again = sessions.reopen_session(session=s, session_id=sid, reason="rain stopped",
                                        actor=ACTOR)
        assert again.status is SessionStatus.running and again.ended_at is None


def seeded_trial(s, sid: int) -> int:
    return sessions.session_detail(session=s, session_id=sid).blocks[0].trials[0].id


def test_end_session_form_preselects_nothing_and_reopen_is_admin_only(console) -> None:
    study = console.create_paper_study()
    for _ in range(6):
        console.register(study)
    session = console.start_session(study)
    text = console.get(session).text
    assert '<option value="" selected>choose...</option>' in text
    sid = session.rsplit("/", 1)[1]
    r = console.post(f"/console/sessions/{sid}/status", {"status": "aborted", "reason": "x"})
    assert r.status_code == 409  # 12 unmarked trials, not confirmed
    r = console.post(f"/console/sessions/{sid}/status",
                     {"status": "aborted", "reason": "rain", "confirm_unmarked": "yes"})
    assert r.status_code == 303
    r = console.post(f"/console/sessions/{sid}/reopen", {"reason": "rain stopped"})
    assert r.status_code == 403  # "exp" is an experimenter, not an admin


# --------------------------------------------------------------------------- registration
def test_registration_is_post_redirect_get_and_a_repost_adds_nobody(console, database) -> None:
    study = console.create_paper_study()
    key = console.get(study).context["page"].registration_key
    form = {"consent_version": "v1", "consent_given": "yes", "registration_key": key,
            "demo_age_band": "25-34", "demo_robot_familiarity": "5"}
    first = console.post(f"{study}/participants", form)
    assert first.status_code == 303
    again = console.post(f"{study}/participants", form)
    assert again.status_code == 303 and again.headers["location"] == first.headers["location"]
    console.get(first.headers["location"])
    console.get(first.headers["location"])  # a reload
    with database.read() as s:
        people = s.exec(__import__("sqlmodel").select(Participant)).all()
    assert len(people) == 1
    assert people[0].demographics == {"age_band": "25-34", "robot_familiarity": "5"}


# --------------------------------------------------------------------------- protocol
def test_unknown_planner_and_oversized_protocol_are_refused(database: Database) -> None:
    bad = paper_protocol().model_copy(update={"conditions": ["edge-mpc", "teleport"]})
    with database.write() as s, pytest.raises(Invalid) as err:
        studies.create_study(session=s, data=StudyCreate(name="x", protocol=bad), actor=ACTOR)
    assert err.value.field == "conditions" and "teleport" in err.value.reason
    with pytest.raises(ValidationError, match=str(MAX_TRIALS_PER_SESSION)):
        StudyProtocol.model_validate({**paper_protocol().model_dump(), "trials_per_block": 60,
                                      "scenarios": ["a", "b"]})
    with pytest.raises(ValidationError, match="conditions"):
        StudyProtocol.model_validate({**paper_protocol().model_dump(),
                                      "conditions": [f"p{i}" for i in range(9)]})


def test_demographics_are_checked_against_the_study(seeded: Seeded, database: Database) -> None:
    with database.write() as s, pytest.raises(Invalid) as err:
        participants.register_participant(session=s, actor=ACTOR, data=ParticipantCreate(
            study_id=seeded.study.id or 0, consent_version="v1", consent_given=True,
            demographics={"age_band": "12-17"}))
    assert err.value.field == "age_band"


# --------------------------------------------------------------------------- exports
def test_exports_flag_incomplete_blocks_and_hold_attempts_and_participants(
    seeded: Seeded, database: Database
) -> None:
    from studyapp import exports

    with database.write() as s:
        first = seeded_trial(s, seeded.session.id or 0)
        sessions.mark_trial(session=s, trial_id=first, actor=ACTOR,
                            data=TrialUpdate(status=TrialStatus.running))
        sessions.record_trial_outcome(session=s, trial_id=first, status=TrialStatus.aborted,
                                      outcome="intervention", notes="", reason="", actor=ACTOR)
        end_all_trials(s, seeded.session.id or 0)
        trials = exports.trials_frame(session=s, study_id=seeded.study.id or 0)
        att = exports.attempts_frame(session=s, study_id=seeded.study.id or 0)
        people = exports.participants_frame(session=s, study_id=seeded.study.id or 0)
    flags = trials.groupby("block_order")["block_trials_completed"].first().tolist()
    assert flags == [0, 1, 1, 1]  # block 0 holds the aborted trial
    assert len(att) == 12 and att.iloc[0]["status"] == "aborted"
    assert people["participant_code"].tolist() == [p.code for p in seeded.participants]
    assert set(people["consent_version"]) == {"v1"} and people["consented_at"].notna().all()
    assert people.iloc[0]["demographics"] == '{"age_band": "25-34", "robot_familiarity": "3"}'
    assert sorted(people["group_label"]) == ["A", "A", "B", "B", "C", "C"]
