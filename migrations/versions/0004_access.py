"""access and audit: study membership, server-side login sessions, keyed audit rows

Revision ID: 0004_access
Revises: 0003
Create Date: 2026-12-14 09:00:00
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0004_access"
down_revision: str | None = "0003"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "study_member",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("study_key", sa.String(length=32), nullable=False),
        sa.Column("experimenter_id", sa.Integer(), nullable=False),
        sa.Column("role", sa.Enum("owner", "experimenter", "observer", name="studyrole"), nullable=False),
        sa.Column("added_at", sa.DateTime(), nullable=False),
        sa.ForeignKeyConstraint(["experimenter_id"], ["experimenter.id"]),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("study_key", "experimenter_id", name="uq_study_member"),
    )
    op.create_index("ix_study_member_study_key", "study_member", ["study_key"])
    op.create_index("ix_study_member_experimenter_id", "study_member", ["experimenter_id"])
    op.create_table(
        "login_session",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("key_hash", sa.String(length=64), nullable=False),
        sa.Column("experimenter_id", sa.Integer(), nullable=False),
        sa.Column("created_at", sa.DateTime(), nullable=False),
        sa.Column("client_ip", sa.String(length=64), nullable=False),
        sa.Column("user_agent", sa.String(length=200), nullable=False),
        sa.Column("revoked_at", sa.DateTime(), nullable=True),
        sa.ForeignKeyConstraint(["experimenter_id"], ["experimenter.id"]),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("key_hash"),
    )
    op.create_index("ix_login_session_experimenter_id", "login_session", ["experimenter_id"])
    # plain ADD COLUMN (no table copy): the append-only triggers on audit_log stay
    op.add_column("audit_log", sa.Column("keyed", sa.Boolean(), nullable=False,
                                         server_default=sa.false()))


def downgrade() -> None:
    op.drop_column("audit_log", "keyed")
    op.drop_index("ix_login_session_experimenter_id", table_name="login_session")
    op.drop_table("login_session")
    op.drop_index("ix_study_member_experimenter_id", table_name="study_member")
    op.drop_index("ix_study_member_study_key", table_name="study_member")
    op.drop_table("study_member")
    if op.get_context().dialect.name == "postgresql":  # its enum type outlives the table
        op.execute("DROP TYPE IF EXISTS studyrole")
