"""matching-simulation jobs (sim_job)

Revision ID: 0006_simjobs
Revises: 0005_design
Create Date: 2026-12-15 15:40:00
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0006_simjobs"
down_revision: str | None = "0005_design"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

_STATUS = ("queued", "running", "done", "cancelled", "failed")


def upgrade() -> None:
    op.create_table(
        "sim_job",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("study_id", sa.Integer(), nullable=False),
        sa.Column("study_key", sa.String(length=32), nullable=False),
        sa.Column("status", sa.Enum(*_STATUS, name="simjobstatus"), nullable=False),
        sa.Column("phase", sa.String(length=16), nullable=False),
        sa.Column("done", sa.Integer(), nullable=False),
        sa.Column("total", sa.Integer(), nullable=False),
        sa.Column("seeds", sa.Integer(), nullable=False),
        sa.Column("bench_trials", sa.Integer(), nullable=False),
        sa.Column("bench_source", sa.String(length=16), nullable=False),
        sa.Column("synthetic", sa.Boolean(), nullable=False),
        sa.Column("out_dir", sa.String(length=1000), nullable=False),
        sa.Column("pid", sa.Integer(), nullable=True),
        sa.Column("attempts", sa.Integer(), nullable=False),
        sa.Column("cancel_requested", sa.Boolean(), nullable=False),
        sa.Column("message", sa.String(length=2000), nullable=False),
        sa.Column("error", sa.String(length=4000), nullable=False),
        sa.Column("created_by", sa.String(length=200), nullable=False),
        sa.Column("created_at", sa.DateTime(), nullable=False),
        sa.Column("started_at", sa.DateTime(), nullable=True),
        sa.Column("heartbeat_at", sa.DateTime(), nullable=True),
        sa.Column("finished_at", sa.DateTime(), nullable=True),
        sa.ForeignKeyConstraint(["study_id"], ["study.id"]),
        sa.PrimaryKeyConstraint("id"),
    )
    op.create_index("ix_sim_job_study_id", "sim_job", ["study_id"], unique=False)
    op.create_index("ix_sim_job_study_key", "sim_job", ["study_key"], unique=False)


def downgrade() -> None:
    op.drop_index("ix_sim_job_study_key", table_name="sim_job")
    op.drop_index("ix_sim_job_study_id", table_name="sim_job")
    op.drop_table("sim_job")
    if op.get_bind().dialect.name == "postgresql":
        op.execute("DROP TYPE IF EXISTS simjobstatus")
