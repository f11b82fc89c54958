"""Exports: DB -> CSV/Parquet -> DataFrame round trip, codebook coverage, bundle contents."""

from __future__ import annotations

import io
import json
import zipfile

import pandas as pd
import pytest
from fastapi.testclient import TestClient

from studyapp import exports
from studyapp.core.db import Database
from studyapp.models import TrialOutcome, TrialStatus, TrialUpdate, WithdrawMode
from studyapp.services import participants, ratings, sessions
from tests.factories import ACTOR, Seeded, end_all_trials


@pytest.fixture
def rated(seeded: Seeded, database: Database) -> Seeded:
    with database.write() as s:
        first = sessions.session_detail(session=s, session_id=seeded.session.id).blocks[0].trials[0]
        sessions.mark_trial(session=s, trial_id=first.id, actor=ACTOR,
                            data=TrialUpdate(status=TrialStatus.running))
        sessions.mark_trial(session=s, trial_id=first.id, actor=ACTOR, data=TrialUpdate(
            status=TrialStatus.completed, outcome=TrialOutcome.collision, notes='a, "b"'))
        end_all_trials(s, seeded.session.id)
        for i, token in enumerate(seeded.tokens[:3]):
            for j, b in enumerate(seeded.blocks):
                ratings.submit_block_ratings(
                    session=s, token=token, block_id=b.id,
                    values={"naturalness": 1 + (i + j) % 7, "comfort": 7 - (i * j) % 7},
                    client_submission_id=f"exp-{i}-{j:04d}")
        participants.withdraw_participant(session=s, participant_id=seeded.participants[2].id,
                                          mode=WithdrawMode.keep, actor=ACTOR)
    return seeded


@pytest.mark.parametrize("table", exports.TABLES)
@pytest.mark.parametrize("fmt", exports.FORMATS)
def test_round_trip(rated: Seeded, database: Database, table: str, fmt: str, tmp_path) -> None:
    with database.read() as s:
        df = exports.table_frame(session=s, study_id=rated.study.id, table=table)
    path = tmp_path / f"{table}.{fmt}"
    path.write_bytes(exports.to_bytes(df, fmt))
    back = exports.read_table(path, table=table, fmt=fmt)
    pd.testing.assert_frame_equal(df, back)
    assert list(df.columns) == [c.name for c in exports.CODEBOOK[table]]


def test_table_contents(rated: Seeded, database: Database) -> None:
    with database.read() as s:
        r = exports.ratings_frame(session=s, study_id=rated.study.id)
        t = exports.trials_frame(session=s, study_id=rated.study.id)
    assert len(r) == 3 * 4 * 2 and len(t) == 12
    assert set(r["participant_code"]) == {"T-001", "T-002", "T-003"}
    assert r["value"].between(1, 7).all()
    assert r.loc[r["participant_code"] == "T-003", "participant_withdrawn"].eq(1).all()
    first = t.iloc[0]
    assert (first["status"], first["outcome"], first["notes"]) == ("completed", "collision",
                                                                    'a, "b"')
    # ended without a Start: an end time and outcome, no start time
    assert t.iloc[1]["outcome"] == "reached_goal" and pd.isna(t.iloc[1]["started_at"])
    assert str(r["submitted_at"].dtype) == "datetime64[us, UTC]"
    # values match the database
    with database.read() as s:
        stored = {(x.participant_code, x.block_id, x.item): x.value
                  for x in ratings.list_ratings(session=s)}
    assert {(a, b, c): v for a, b, c, v in
            r[["participant_code", "block_id", "item", "value"]].itertuples(index=False)
            } == stored


def test_bundle(admin_client: TestClient, rated: Seeded) -> None:
    r = admin_client.get(f"/api/studies/{rated.study.id}/bundle.zip")
    assert r.status_code == 200 and r.headers["content-type"] == "application/zip"
    z = zipfile.ZipFile(io.BytesIO(r.content))
    assert set(z.namelist()) == {
        "ratings.csv", "ratings.parquet", "trials.csv", "trials.parquet", "codebook.json",
        "attempts.csv", "attempts.parquet", "participants.csv", "participants.parquet",
        "codebook.md", "protocol.json", "audit_log.csv", "audit_verification.json",
        "robot_samples.parquet", "robot_events.parquet"}
    assert json.loads(z.read("audit_verification.json"))["ok"] is True
    assert json.loads(z.read("protocol.json"))[0]["protocol"]["trials_per_block"] == 3
    codebook = json.loads(z.read("codebook.json"))
    assert {c["name"] for c in codebook["ratings"]} == set(
        pd.read_csv(io.BytesIO(z.read("ratings.csv"))).columns)
    back = exports.read_table(z.read("ratings.parquet"), table="ratings", fmt="parquet")
    assert len(back) == 24
    r = admin_client.get(f"/api/studies/{rated.study.id}/export/trials.csv")
    assert r.status_code == 200 and r.text.startswith("trial_id,study_key")
    assert admin_client.get(f"/api/studies/{rated.study.id}/export/x.csv").status_code == 422
    # identity only as the pseudonymous code: no token hash anywhere in the bundle
    blob = b"".join(z.read(n) for n in z.namelist())
    assert all(p.token_hash.encode() not in blob for p in rated.participants)


@pytest.mark.parametrize("notes", ["=HYPERLINK(\"http://x\")", "+1+1", "-2+3", "@SUM(A1)",
                                   "\tcmd", "'=already quoted"])
def test_csv_cells_are_formula_safe(seeded: Seeded, database: Database, notes: str) -> None:
    with database.write() as s:
        trial = sessions.session_detail(session=s, session_id=seeded.session.id).blocks[0].trials[0]
        sessions.mark_trial(session=s, trial_id=trial.id, actor=ACTOR, data=TrialUpdate(
            status=TrialStatus.completed, outcome=TrialOutcome.other, notes=notes))
    with database.read() as s:
        df = exports.table_frame(session=s, study_id=seeded.study.id, table="trials")
    data = exports.to_bytes(df, "csv")
    cells = pd.read_csv(io.BytesIO(data), dtype=str, keep_default_na=False)
    row = cells[cells["trial_id"] == str(trial.id)].iloc[0]
    assert row["notes"] == "'" + notes  # a spreadsheet shows it as text, never runs it
    assert all(not c.startswith(exports.FORMULA_STARTS) for c in cells.to_numpy().ravel()
               if not c.lstrip("-").replace(".", "", 1).isdigit())  # numbers stay numbers
    back = exports.read_table(data, table="trials", fmt="csv")
    assert back.loc[back["trial_id"] == trial.id, "notes"].iloc[0] == notes
    assert exports.FORMULA_NOTE in exports.codebook_markdown()
