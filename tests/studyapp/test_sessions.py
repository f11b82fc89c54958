"""Sessions: counterbalancing rows (no-shows keep theirs), groups, blocks, trials, balance."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient
from sqlmodel import col, select

from studyapp.core.db import Database
from studyapp.errors import Conflict, Invalid
from studyapp.models import (
    AuditLog,
    SessionCreate,
    SessionStatus,
    SessionUpdate,
    Trial,
    TrialOutcome,
    TrialStatus,
    TrialUpdate,
)
from studyapp.services import attempts, sessions
from tests.factories import (
    ACTOR,
    Seeded,
    end_all_trials,
    make_participants,
    make_session,
    make_study,
)


def test_paper_session_layout(seeded: Seeded, database: Database) -> None:
    with database.read() as s:
        detail = sessions.session_detail(session=s, session_id=seeded.session.id)
    assert detail.cb_row == 0 and detail.status is SessionStatus.scheduled
    assert [len(g.participant_codes) for g in detail.groups] == [2, 2, 2]
    assert [g.label for g in detail.groups] == ["A", "B", "C"]
    # 4 blocks (scenario x planner), 3 trials each: 12 trials
    assert len(detail.blocks) == 4
    assert sorted((b.scenario, b.condition) for b in detail.blocks) == sorted(
        (sc, c) for sc in ("cross", "flow") for c in ("edge-mpc", "crowdattn-rl"))
    trials = [t for b in detail.blocks for t in b.trials]
    assert [t.seq for t in trials] == list(range(12))
    for b in detail.blocks:
        assert [t.repetition for t in b.trials] == [0, 1, 2]
        # groups rotate: each group stands at each of the 3 positions once per block
        for g in range(3):
            assert sorted(t.start_positions[g] for t in b.trials) == [0, 1, 2]
        for t in b.trials:
            assert sorted(t.start_positions) == [0, 1, 2]
    # per scenario both planners, consecutively
    assert {b.scenario for b in detail.blocks[:2]} == {detail.blocks[0].scenario}


def test_no_show_keeps_its_row(database: Database) -> None:
    with database.write() as s:
        study = make_study(s)
        people = [p for p, _ in make_participants(s, study_id=study.id, n=18)]
        first = make_session(s, study=study, people=people[:6])
        sessions.update_session(session=s, session_id=first.id, actor=ACTOR,
                                data=SessionUpdate(status=SessionStatus.no_show))
        # no-show participants may be rescheduled; the new session takes the next row
        second = make_session(s, study=study, people=people[:6])
        third = make_session(s, study=study, people=people[6:12])
        assert [first.cb_row, second.cb_row, third.cb_row] == [0, 1, 2]
        orders = [[b.condition for b in sessions.session_blocks(session=s, session_id=x.id)][:2]
                  for x in (second, third)]
        assert orders[0] == orders[1][::-1]  # planner order flips between sessions
        bal = sessions.balance(session=s, study_id=study.id)
        assert (bal.n_sessions, bal.n_sequences, bal.next_cb_row) == (2, 4, 3)
        assert bal.balanced
        assert all(v == [2, 2] for v in bal.position_counts.values())


def test_group_validation(database: Database) -> None:
    with database.write() as s:
        study = make_study(s)
        ids = [p.id for p, _ in make_participants(s, study_id=study.id, n=7)]
        for groups in ([ids[:2], ids[2:4]], [ids[:2], ids[2:4], ids[4:5]],
                       [ids[:2], ids[2:4], [ids[0], ids[5]]], [ids[:2], ids[2:4], [ids[4], 999]]):
            with pytest.raises(Invalid) as err:
                sessions.start_session(session=s, actor=ACTOR, data=SessionCreate(
                    study_id=study.id, session_date="2026-05-04", groups=groups))
            assert err.value.field == "groups"
        sessions.start_session(session=s, actor=ACTOR, data=SessionCreate(
            study_id=study.id, session_date="2026-05-04", groups=[ids[:2], ids[2:4], ids[4:6]]))
        with pytest.raises(Conflict, match="already in a session"):
            sessions.start_session(session=s, actor=ACTOR, data=SessionCreate(
                study_id=study.id, session_date="2026-05-05",
                groups=[ids[:2], ids[2:4], [ids[5], ids[6]]]))


def test_trial_status_moves(seeded: Seeded, database: Database) -> None:
    with database.write() as s:
        trials = [t for b in sessions.session_detail(session=s, session_id=seeded.session.id).blocks
                  for t in b.trials]
        t0, t1 = trials[0].id, trials[1].id
        with pytest.raises(Conflict):
            sessions.mark_trial(session=s, trial_id=t0, actor=ACTOR,
                                data=TrialUpdate(status=TrialStatus.interrupted))
        t = sessions.mark_trial(session=s, trial_id=t0, actor=ACTOR,
                                data=TrialUpdate(status=TrialStatus.running))
        assert t.started_at is not None
        assert sessions.get_session(session=s, session_id=seeded.session.id).status == "running"
        with pytest.raises(Conflict, match="still running"):
            sessions.mark_trial(session=s, trial_id=t1, actor=ACTOR,
                                data=TrialUpdate(status=TrialStatus.running))
        sessions.mark_trial(session=s, trial_id=t0, actor=ACTOR,
                            data=TrialUpdate(status=TrialStatus.interrupted, notes="battery"))
        sessions.mark_trial(session=s, trial_id=t0, actor=ACTOR,
                            data=TrialUpdate(status=TrialStatus.running))
        t = sessions.mark_trial(session=s, trial_id=t0, actor=ACTOR, data=TrialUpdate(
            status=TrialStatus.completed, outcome=TrialOutcome.reached_goal))
        # the re-run is attempt 2; attempt 1 keeps how it ended (notes included)
        assert (t.status, t.outcome, t.notes) == ("completed", "reached_goal", "")
        assert t.ended_at is not None and t.ended_at >= t.started_at
        rows = attempts.list_attempts(session=s, trial_ids=[t0])
        assert [(a.attempt, a.status, a.outcome, a.notes) for a in rows] == [
            (1, "interrupted", None, "battery"), (2, "completed", "reached_goal", "")]
        assert rows[0].ended_at is not None and rows[0].ended_at <= rows[1].started_at
        assert rows[1].started_at == t.started_at and rows[1].ended_at == t.ended_at


def test_session_api(admin_client: TestClient, seeded: Seeded) -> None:
    r = admin_client.get(f"/api/sessions/{seeded.session.id}")
    assert r.status_code == 200 and len(r.json()["blocks"]) == 4
    trial_id = r.json()["blocks"][0]["trials"][0]["id"]
    r = admin_client.patch(f"/api/trials/{trial_id}", json={"status": "running"})
    assert r.status_code == 200 and r.json()["status"] == "running"
    r = admin_client.patch(f"/api/trials/{trial_id}", json={"status": "flying"})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"][-1] == "status"
    r = admin_client.patch(f"/api/sessions/{seeded.session.id}", json={"status": "no_show"})
    assert r.status_code == 409
    r = admin_client.get(f"/api/studies/{seeded.study.id}/balance")
    assert r.status_code == 200 and r.json()["next_cb_row"] == 1


def test_williams_design_balances_after_a_full_cycle(database: Database) -> None:
    from studyapp.models import RatingItem, StudyProtocol

    proto = StudyProtocol(
        conditions=["straight", "ped-linear", "edge-mpc"], scenarios=["open"],
        trials_per_block=2, n_groups=2,
        group_size=1, counterbalancing="williams", seed=5,
        rating_items=[RatingItem(key="comfort", prompt="?", anchors={1: "lo", 7: "hi"})])
    with database.write() as s:
        study = make_study(s, protocol=proto)
        people = [p for p, _ in make_participants(s, study_id=study.id, n=12)]
        orders = []
        for k in range(6):  # odd n = 3: a Williams design has 2n = 6 rows
            sess = make_session(s, study=study, people=people[2 * k:2 * k + 2])
            blocks = sessions.session_blocks(session=s, session_id=sess.id)
            assert [len(sessions.session_detail(session=s, session_id=sess.id).blocks[0].trials)
                    ] == [2]
            orders.append(tuple(b.condition for b in blocks))
            bal = sessions.balance(session=s, study_id=study.id)
            assert bal.balanced == (k == 5)
        assert len(set(orders)) == 6
        # each ordered pair of distinct conditions follows directly exactly twice
        assert {p.count for p in bal.pair_counts} == {2}


def test_run_sheet_completes_a_scheduled_trial_directly(seeded: Seeded,
                                                         database: Database) -> None:
    with database.write() as s:
        trial = sessions.session_detail(session=s, session_id=seeded.session.id).blocks[0].trials[0]
        t = sessions.mark_trial(session=s, trial_id=trial.id, actor=ACTOR, data=TrialUpdate(
            status=TrialStatus.completed, outcome=TrialOutcome.timeout))
        assert (t.status, t.started_at is None, t.ended_at is not None) == (
            "completed", True, True)
        assert sessions.get_session(session=s, session_id=seeded.session.id).status == "running"
        with pytest.raises(Conflict):
            sessions.mark_trial(session=s, trial_id=trial.id, actor=ACTOR,
                                data=TrialUpdate(status=TrialStatus.running))


def test_session_progress(seeded: Seeded, database: Database) -> None:
    from studyapp.models import WithdrawMode
    from studyapp.services import participants, ratings

    with database.write() as s:
        end_all_trials(s, seeded.session.id)
        b0, b1 = seeded.blocks[0], seeded.blocks[1]
        ratings.submit_block_ratings(session=s, token=seeded.tokens[0], block_id=b0.id,
                                     values={"naturalness": 3, "comfort": 4},
                                     client_submission_id="prog-0001")
        ratings.submit_rating(session=s, token=seeded.tokens[1], data=ratings.RatingCreate(
            block_id=b1.id, item="comfort", value=2, client_submission_id="prog-0002"))
        participants.withdraw_participant(session=s, participant_id=seeded.participants[5].id,
                                          mode=WithdrawMode.keep, actor=ACTOR)
        prog = sessions.session_progress(session=s, session_id=seeded.session.id)
    assert [p.participant_code for p in prog] == [f"T-{i:03d}" for i in range(1, 7)]
    assert [p.group_label for p in prog] == ["A", "A", "B", "B", "C", "C"]
    first = prog[0].blocks
    assert [b.block_id for b in first] == [b.id for b in seeded.blocks]
    assert (first[0].rated_items, first[0].complete) == (["comfort", "naturalness"], True)
    assert (prog[1].blocks[1].rated_items, prog[1].blocks[1].complete) == (["comfort"], False)
    assert [p.blocks_complete for p in prog[:2]] == [1, 0]
    assert [p.withdrawn for p in prog] == [False] * 5 + [True]


def test_manual_outcome_is_one_step_and_a_correction_needs_a_reason(
    database: Database, seeded: Seeded
) -> None:
    with database.write() as s:
        block_id = sessions.session_blocks(session=s, session_id=seeded.session.id or 0)[0].id
        first = s.exec(select(Trial).where(Trial.block_id == block_id)
                       .order_by(col(Trial.seq))).first()
        assert first is not None and first.status is TrialStatus.scheduled
        tid = first.id or 0
        with pytest.raises(Invalid, match="outcome"):  # End needs an outcome
            sessions.record_trial_outcome(session=s, trial_id=tid, status=TrialStatus.completed,
                                          outcome=None, notes="fine", reason="", actor=ACTOR)
        t = sessions.record_trial_outcome(session=s, trial_id=tid, status=TrialStatus.completed,
                                          outcome=TrialOutcome.reached_goal, notes="fine",
                                          reason="", actor=ACTOR)
        assert t.status is TrialStatus.completed and t.notes == "fine"
        rows = s.exec(select(AuditLog).where(AuditLog.entity == "trial",
                                             AuditLog.entity_id == str(tid))).all()
        # one status row (scheduled -> completed, no detour through running) and the notes
        assert [(r.field, r.old, r.new) for r in rows] == [
            ("status", '"scheduled"', '"completed"'), ("outcome", None, '"reached_goal"'),
            ("notes", '""', '"fine"')]
        with pytest.raises(Invalid) as err:
            sessions.record_trial_outcome(session=s, trial_id=tid, status=TrialStatus.aborted,
                                          outcome=None, notes="changed", reason="",
                                          actor=ACTOR)
        assert err.value.field == "reason"
        s.rollback()
        t = sessions.record_trial_outcome(session=s, trial_id=tid, status=TrialStatus.aborted,
                                          outcome=None, notes="changed", reason="typo",
                                          actor=ACTOR)
        assert t.status is TrialStatus.completed and t.notes == "changed"  # status kept
        # the JSON route's mark_trial keeps the same rule
        with pytest.raises(Invalid):
            sessions.mark_trial(session=s, trial_id=tid, actor=ACTOR,
                                data=TrialUpdate(status=TrialStatus.completed, notes="x"))
