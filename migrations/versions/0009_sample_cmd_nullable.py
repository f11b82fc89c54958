"""robot samples may have no command (a bag imported without /cmd_vel)

Revision ID: 0009_sample_cmd_nullable
Revises: 0008_run_states
Create Date: 2026-12-24 09:30:00

``robot_sample.cmd_a`` and ``cmd_b`` become nullable: an imported bag without ``/cmd_vel``
stores no command rather than a made-up zero. SQLite rebuilds the table (batch mode); the
downgrade writes 0 where no command was stored.
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0009_sample_cmd_nullable"
down_revision: str | None = "0008_run_states"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("robot_sample") as batch:
        batch.alter_column("cmd_a", existing_type=sa.Float(), nullable=True)
        batch.alter_column("cmd_b", existing_type=sa.Float(), nullable=True)


def downgrade() -> None:
    op.execute("UPDATE robot_sample SET cmd_a = 0 WHERE cmd_a IS NULL")
    op.execute("UPDATE robot_sample SET cmd_b = 0 WHERE cmd_b IS NULL")
    with op.batch_alter_table("robot_sample") as batch:
        batch.alter_column("cmd_a", existing_type=sa.Float(), nullable=False)
        batch.alter_column("cmd_b", existing_type=sa.Float(), nullable=False)
