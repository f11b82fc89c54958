"""audit rows attributed to a study (audit_log.study_id), back-filled where derivable

Revision ID: 0007_audit_study
Revises: 0006_simjobs
Create Date: 2026-12-15 16:00:00

The back-fill follows the rule of ``studyapp.services.scope.study_of_entity``: study ->
itself; participant, session -> their study; block, trial -> their session's; robot run ->
its trial's; rating -> its participant's, and a rating deleted since (withdrawal with data
deletion) -> the block named in its row's reason ("block N item K"); robot settings -> the
first version of their study key. Accounts and login sessions stay NULL. ``study_id`` is not
hashed, so the chain still verifies. On SQLite the append-only triggers are dropped for the
back-fill and created again.
"""

import re
from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0007_audit_study"
down_revision: str | None = "0006_simjobs"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

_ID = "CAST({} AS VARCHAR(64)) = audit_log.entity_id"
#: entity -> the subquery giving its study id
_STUDY_OF = {
    "study": "SELECT st.id FROM study st WHERE " + _ID.format("st.id"),
    "participant": "SELECT p.study_id FROM participant p WHERE " + _ID.format("p.id"),
    "session": "SELECT s.study_id FROM study_session s WHERE " + _ID.format("s.id"),
    "block": "SELECT s.study_id FROM block b JOIN study_session s ON s.id = b.session_id "
             "WHERE " + _ID.format("b.id"),
    "trial": "SELECT s.study_id FROM trial t JOIN study_session s ON s.id = t.session_id "
             "WHERE " + _ID.format("t.id"),
    "robot_run": "SELECT s.study_id FROM robot_run r JOIN trial t ON t.id = r.trial_id "
                 "JOIN study_session s ON s.id = t.session_id WHERE " + _ID.format("r.id"),
    "rating": "SELECT p.study_id FROM rating r JOIN participant p ON p.id = r.participant_id "
              "WHERE " + _ID.format("r.id"),
    "robot_settings": "SELECT MIN(st.id) FROM robot_settings rs JOIN study st "
                      "ON st.key = rs.study_key WHERE " + _ID.format("rs.id"),
}
_BLOCK_REASON = re.compile(r"^block (\d{1,18}) item ")


def _backfill() -> None:
    bind = op.get_bind()
    for entity, subquery in _STUDY_OF.items():
        bind.execute(sa.text(f"UPDATE audit_log SET study_id = ({subquery}) "
                             "WHERE entity = :entity AND study_id IS NULL"), {"entity": entity})
    # ratings deleted since: their row's reason names the block
    block_study = sa.text("SELECT s.study_id FROM block b JOIN study_session s "
                          "ON s.id = b.session_id WHERE b.id = :block_id")
    rows = bind.execute(sa.text("SELECT id, reason FROM audit_log WHERE entity = 'rating' "
                                "AND study_id IS NULL")).all()
    for row_id, reason in rows:
        match = _BLOCK_REASON.match(reason or "")
        study_id = (bind.execute(block_study, {"block_id": int(match.group(1))}).scalar()
                    if match else None)
        if study_id is not None:
            bind.execute(sa.text("UPDATE audit_log SET study_id = :sid WHERE id = :id"),
                         {"sid": study_id, "id": row_id})


def upgrade() -> None:
    sqlite = op.get_context().dialect.name == "sqlite"
    # plain ADD COLUMN (no table copy): the append-only triggers on audit_log stay
    op.add_column("audit_log", sa.Column("study_id", sa.Integer(), nullable=True))
    op.create_index("ix_audit_log_study_id", "audit_log", ["study_id"], unique=False)
    if sqlite:
        op.execute("DROP TRIGGER IF EXISTS audit_log_no_update")
    _backfill()
    if sqlite:
        op.execute("CREATE TRIGGER audit_log_no_update BEFORE UPDATE ON audit_log "
                   "BEGIN SELECT RAISE(ABORT, 'audit_log is append-only'); END")


def downgrade() -> None:
    op.drop_index("ix_audit_log_study_id", table_name="audit_log")
    with op.batch_alter_table("audit_log", schema=None, recreate="never") as batch_op:
        batch_op.drop_column("study_id")
