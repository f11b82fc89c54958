"""Who can join a new session: one rule (``sessions.joinable_participants``), used by the
console's new-session page and enforced by ``start_session`` (the JSON route's service)."""

from __future__ import annotations

import datetime as dt

import pytest
from fastapi.testclient import TestClient

from studyapp.core.db import Database
from studyapp.errors import Conflict, Invalid
from studyapp.models import (
    Experimenter,
    SessionCreate,
    SessionStatus,
    SessionUpdate,
    WithdrawMode,
)
from studyapp.services import participants, sessions
from tests.factories import ACTOR, Seeded, login, make_participants


def _codes(database: Database, study_id: int) -> list[str]:
    with database.read() as s:
        return [p.code for p in sessions.joinable_participants(session=s, study_id=study_id)]


def _start(database: Database, study_id: int, ids: list[int]) -> None:
    with database.write() as s:
        sessions.start_session(session=s, actor=ACTOR, data=SessionCreate(
            study_id=study_id, session_date=dt.date(2026, 6, 1),
            groups=[ids[0:2], ids[2:4], ids[4:6]]))


def test_joinable_is_what_start_session_accepts(database: Database, seeded: Seeded,
                                                client: TestClient, admin: Experimenter) -> None:
    study_id = seeded.study.id or 0
    with database.write() as s:
        new = [p for p, _ in make_participants(s, study_id=study_id, n=7, prefix="U")]
        participants.withdraw_participant(session=s, participant_id=new[6].id or 0,
                                          mode=WithdrawMode.keep, actor=ACTOR)
    # the six seeded ones are in a scheduled session, U-007 has withdrawn
    assert _codes(database, study_id) == [f"U-{i:03d}" for i in range(1, 7)]
    r = login(client, admin.username).get(f"/console/studies/{study_id}/sessions/new")
    assert r.status_code == 200, r.text
    page = r.context["page"]  # type: ignore[attr-defined]
    assert [code for _, code in page.participants] == _codes(database, study_id)
    # start_session refuses the ones the list leaves out, for the reason the rule names
    ids = [p.id or 0 for p in new[:6]]
    with pytest.raises(Conflict, match="already in a session: T-001"):
        _start(database, study_id, [seeded.participants[0].id or 0, *ids[1:]])
    with pytest.raises(Invalid, match="U-007 has withdrawn"):
        _start(database, study_id, [new[6].id or 0, *ids[1:]])
    _start(database, study_id, ids)
    assert _codes(database, study_id) == []
    # a no-show session does not count: its participants can join again
    with database.write() as s:
        sessions.update_session(session=s, session_id=seeded.session.id or 0, actor=ACTOR,
                                data=SessionUpdate(status=SessionStatus.no_show))
    assert _codes(database, study_id) == [f"T-{i:03d}" for i in range(1, 7)]
