"""design validity: trial attempts (every start of a trial kept), participants' demographics
and registration key

Revision ID: 0005_design
Revises: 0004_access
Create Date: 2026-12-14 10:00:00
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0005_design"
down_revision: str | None = "0004_access"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

_TRIAL_STATUS = ("scheduled", "running", "completed", "aborted", "interrupted")
_OUTCOME = ("reached_goal", "collision", "timeout", "intervention", "other")


def upgrade() -> None:
    op.create_table(
        "trial_attempt",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("trial_id", sa.Integer(), nullable=False),
        sa.Column("session_id", sa.Integer(), nullable=False),
        sa.Column("attempt", sa.Integer(), nullable=False),
        sa.Column("status", sa.Enum(*_TRIAL_STATUS, name="trialstatus"), nullable=False),
        sa.Column("outcome", sa.Enum(*_OUTCOME, name="trialoutcome"), nullable=True),
        sa.Column("started_at", sa.DateTime(), nullable=True),
        sa.Column("ended_at", sa.DateTime(), nullable=True),
        sa.Column("utc_offset_min", sa.Integer(), nullable=False),
        sa.Column("notes", sa.String(length=5000), nullable=False),
        sa.ForeignKeyConstraint(["trial_id"], ["trial.id"]),
        sa.ForeignKeyConstraint(["session_id"], ["study_session.id"]),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("trial_id", "attempt", name="uq_trial_attempt"),
    )
    op.create_index("ix_trial_attempt_trial_id", "trial_attempt", ["trial_id"], unique=False)
    op.create_index("ix_trial_attempt_session_id", "trial_attempt", ["session_id"],
                    unique=False)
    # trials that already started or ended get their one attempt so far
    op.execute(
        "INSERT INTO trial_attempt (trial_id, session_id, attempt, status, outcome, started_at,"
        " ended_at, utc_offset_min, notes) SELECT id, session_id, 1, status, outcome,"
        " started_at, ended_at, utc_offset_min, notes FROM trial WHERE status != 'scheduled'"
    )
    with op.batch_alter_table("participant", schema=None) as batch_op:
        batch_op.add_column(
            sa.Column("demographics", sa.JSON(), nullable=False, server_default="{}"))
        batch_op.add_column(sa.Column("registration_key", sa.String(length=64), nullable=True))
        batch_op.create_index("ix_participant_registration_key", ["registration_key"],
                              unique=True)


def downgrade() -> None:
    # no table copy: on SQLite (>= 3.35, native DROP COLUMN) copying ``participant`` would drop
    # a table that rating and group_member rows reference, which
    # ``foreign_keys=ON`` refuses (and the pragma cannot change inside the migration's
    # transaction)
    with op.batch_alter_table("participant", schema=None, recreate="never") as batch_op:
        batch_op.drop_index("ix_participant_registration_key")
        batch_op.drop_column("registration_key")
        batch_op.drop_column("demographics")
    op.drop_index("ix_trial_attempt_session_id", table_name="trial_attempt")
    op.drop_index("ix_trial_attempt_trial_id", table_name="trial_attempt")
    op.drop_table("trial_attempt")
