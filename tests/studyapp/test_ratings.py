"""Rating submission: validation (422 naming the field, nothing stored), idempotency, tokens."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import func
from sqlmodel import select

from studyapp.core.db import Database
from studyapp.errors import Invalid, NotFound
from studyapp.models import Rating, RatingCreate, WithdrawMode
from studyapp.services import participants, ratings
from tests.factories import ACTOR, Seeded, end_all_trials


@pytest.fixture(autouse=True)
def _trials_ended(request: pytest.FixtureRequest) -> None:
    """Every trial of the seeded session ended: its blocks can be rated (tests of the 409
    before that are in test_design_rating_gate.py)."""
    if "seeded" in request.fixturenames:
        seeded: Seeded = request.getfixturevalue("seeded")
        database: Database = request.getfixturevalue("database")
        with database.write() as s:
            end_all_trials(s, seeded.session.id or 0)


def n_ratings(database: Database) -> int:
    with database.read() as s:
        return int(s.exec(select(func.count()).select_from(Rating)).one())


def body(seeded: Seeded, **over: object) -> dict[str, object]:
    b: dict[str, object] = {"block_id": seeded.blocks[0].id, "item": "naturalness",
                            "value": 5, "client_submission_id": "sub-0000001"}
    b.update(over)
    return {k: v for k, v in b.items() if v is not ...}


@pytest.mark.parametrize(
    ("over", "field"),
    [
        ({"value": 0}, "value"),
        ({"value": 8}, "value"),
        ({"value": 3.5}, "value"),
        ({"value": "x"}, "value"),
        ({"value": True}, "value"),
        ({"value": ...}, "value"),
        ({"item": ...}, "item"),
        ({"item": "speed"}, "item"),
        ({"block_id": 999_999}, "block_id"),
        ({"block_id": ...}, "block_id"),
        ({"client_submission_id": "short"}, "client_submission_id"),
    ],
)
def test_bad_rating_is_422_naming_the_field_and_stores_nothing(
    client: TestClient, seeded: Seeded, database: Database, over: dict[str, object], field: str
) -> None:
    r = client.post(f"/api/p/{seeded.tokens[0]}/ratings", json=body(seeded, **over))
    assert r.status_code == 422, r.text
    locs = [e["loc"] for e in r.json()["detail"]]
    assert any(loc[-1] == field for loc in locs), locs
    assert n_ratings(database) == 0


def test_same_submission_id_twice_stores_one_row(
    client: TestClient, seeded: Seeded, database: Database
) -> None:
    url = f"/api/p/{seeded.tokens[0]}/ratings"
    first = client.post(url, json=body(seeded))
    second = client.post(url, json=body(seeded))
    assert first.status_code == second.status_code == 200
    assert first.json() == second.json()
    assert first.json()["participant_code"] == seeded.participants[0].code
    assert n_ratings(database) == 1


def test_reused_submission_id_with_other_value_or_rerating_is_409(
    client: TestClient, seeded: Seeded, database: Database
) -> None:
    url = f"/api/p/{seeded.tokens[0]}/ratings"
    assert client.post(url, json=body(seeded)).status_code == 200
    assert client.post(url, json=body(seeded, value=6)).status_code == 409
    r = client.post(url, json=body(seeded, client_submission_id="sub-0000002"))
    assert r.status_code == 409
    assert n_ratings(database) == 1


def test_unknown_token_and_other_sessions_block_are_404(
    client: TestClient, seeded: Seeded, database: Database
) -> None:
    assert client.post("/api/p/not-a-token/ratings", json=body(seeded)).status_code == 404
    from tests.factories import seed_study

    with database.write() as s:
        other = seed_study(s, prefix="U")
    # participant 0 of the first session posting to a block of the other session
    r = client.post(f"/api/p/{seeded.tokens[0]}/ratings",
                    json=body(seeded, block_id=other.blocks[0].id))
    assert r.status_code == 404
    # and the other session's participant cannot rate the first session's block
    r = client.post(f"/api/p/{other.tokens[0]}/ratings", json=body(seeded))
    assert r.status_code == 404
    assert n_ratings(database) == 0


def test_withdrawn_participant_token_stops_working(
    client: TestClient, seeded: Seeded, database: Database
) -> None:
    with database.write() as s:
        participants.withdraw_participant(session=s, participant_id=seeded.participants[1].id,
                                          mode=WithdrawMode.keep, actor=ACTOR)
    r = client.post(f"/api/p/{seeded.tokens[1]}/ratings", json=body(seeded))
    assert r.status_code == 404


def test_every_participant_rates_every_block(seeded: Seeded, database: Database) -> None:
    with database.write() as s:
        for i, token in enumerate(seeded.tokens):
            for b in seeded.blocks:
                ratings.submit_block_ratings(session=s, token=token, block_id=b.id,
                                             values={"naturalness": "4", "comfort": 6},
                                             client_submission_id=f"form-{i}-{b.id:04d}")
    # 6 participants x 4 blocks x 2 items: the paper's 6 responses per item per block
    assert n_ratings(database) == 6 * 4 * 2
    with database.read() as s:
        assert ratings.rated_items(session=s, participant_id=seeded.participants[0].id,
                                   block_id=seeded.blocks[0].id) == {"naturalness": 4,
                                                                     "comfort": 6}


@pytest.mark.parametrize(
    ("values", "field"),
    [({"naturalness": 4}, "comfort"), ({"naturalness": 4, "comfort": "3.5"}, "comfort"),
     ({"naturalness": 0, "comfort": 3}, "naturalness"),
     ({"naturalness": 4, "comfort": 3, "speed": 2}, "speed")],
)
def test_block_form_is_all_or_nothing(
    seeded: Seeded, database: Database, values: dict[str, object], field: str
) -> None:
    with database.write() as s, pytest.raises(Invalid) as err:
        ratings.submit_block_ratings(session=s, token=seeded.tokens[0],
                                     block_id=seeded.blocks[0].id,
                                     values=values, client_submission_id="form-00000001")
    assert err.value.field == field
    assert n_ratings(database) == 0


def test_service_rejects_other_participants_block(seeded: Seeded, database: Database) -> None:
    with database.write() as s:
        from tests.factories import seed_study

        other = seed_study(s, prefix="V")
        with pytest.raises(NotFound):
            ratings.submit_rating(session=s, token=other.tokens[0], data=RatingCreate(
                block_id=seeded.blocks[0].id, item="comfort", value=3,
                client_submission_id="svc-00000001"))


def test_form_screen_is_stored_all_or_nothing(client: TestClient, seeded: Seeded,
                                              database: Database) -> None:
    """The form's route: a screen whose second item conflicts stores not even the first."""
    token, block = seeded.tokens[0], seeded.blocks[0].id
    url = f"/api/p/{token}/blocks/{block}/ratings"
    first, second = seeded.items  # the paper's two items, in the protocol's order
    r = client.post(f"/api/p/{token}/ratings", json={
        "block_id": block, "item": second, "value": 2, "client_submission_id": "item-0000001"})
    assert r.status_code == 200, r.text
    r = client.post(url, json={"values": {first: 5, second: 6},
                               "client_submission_id": "screen-000001"})
    assert r.status_code == 409 and second in r.json()["detail"]
    assert n_ratings(database) == 1  # the first item was rolled back with the second
    # a full screen on another block: both stored, and a resend stores nothing twice
    other = seeded.blocks[1].id
    body = {"values": {first: 5, second: 6}, "client_submission_id": "screen-000002"}
    r1 = client.post(f"/api/p/{token}/blocks/{other}/ratings", json=body)
    r2 = client.post(f"/api/p/{token}/blocks/{other}/ratings", json=body)
    assert r1.status_code == r2.status_code == 200
    assert r1.json() == r2.json() and {x["item"]: x["value"] for x in r1.json()} == {
        first: 5, second: 6}
    assert n_ratings(database) == 3
    r = client.post(f"/api/p/{token}/blocks/{other}/ratings",
                    json={"values": {first: 8}, "client_submission_id": "screen-000003"})
    assert r.status_code == 422
