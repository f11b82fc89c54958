"""robot runs end ``left_field`` (geofence) or ``stuck`` (no progress)

Revision ID: 0008_run_states
Revises: 0007_audit_study
Create Date: 2026-12-24 09:00:00

Two values join the ``runstate`` enum. On PostgreSQL it is a native type and gets them with
``ALTER TYPE ... ADD VALUE``; on SQLite the column is a VARCHAR without a CHECK constraint, as
long as the longest value (``interrupted``), so nothing changes there. The downgrade moves runs
in the new states to ``failed`` (PostgreSQL cannot drop an enum value; the type is rebuilt).
"""

from collections.abc import Sequence

from alembic import op

revision: str = "0008_run_states"
down_revision: str | None = "0007_audit_study"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

_OLD = ("starting", "running", "paused", "goal", "collision", "timeout", "stopped",
        "aborted", "failed", "interrupted", "imported")
_NEW = ("left_field", "stuck")


def upgrade() -> None:
    if op.get_bind().dialect.name == "postgresql":
        with op.get_context().autocommit_block():
            for value in _NEW:
                op.execute(f"ALTER TYPE runstate ADD VALUE IF NOT EXISTS '{value}'")


def downgrade() -> None:
    op.execute("UPDATE robot_run SET state = 'failed' WHERE state IN ('left_field', 'stuck')")
    if op.get_bind().dialect.name == "postgresql":
        values = ", ".join(f"'{v}'" for v in _OLD)
        op.execute("ALTER TYPE runstate RENAME TO runstate_old")
        op.execute(f"CREATE TYPE runstate AS ENUM ({values})")
        op.execute("ALTER TABLE robot_run ALTER COLUMN state TYPE runstate "
                   "USING state::text::runstate")
        op.execute("DROP TYPE runstate_old")
