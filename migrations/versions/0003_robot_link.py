"""robot link: robot settings, runs, telemetry batches, samples, events

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-14 09:00:00
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0003"
down_revision: str | None = "0002"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

_RUN_STATES = ("starting", "running", "paused", "goal", "collision", "timeout", "stopped",
               "aborted", "failed", "interrupted", "imported")


def upgrade() -> None:
    op.create_table(
        "robot_settings",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("study_key", sa.String(length=32), nullable=False),
        sa.Column("agent_url", sa.String(length=500), nullable=False),
        sa.Column("token", sa.String(length=200), nullable=False),
        sa.Column("updated_at", sa.DateTime(), nullable=False),
        sa.PrimaryKeyConstraint("id"),
    )
    op.create_index("ix_robot_settings_study_key", "robot_settings", ["study_key"], unique=True)
    op.create_table(
        "robot_run",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("run_id", sa.String(length=64), nullable=False),
        sa.Column("study_key", sa.String(length=32), nullable=False),
        sa.Column("trial_id", sa.Integer(), nullable=False),
        sa.Column("attempt", sa.Integer(), nullable=False),
        sa.Column("planner", sa.String(length=64), nullable=False),
        sa.Column("planner_stand_in", sa.String(length=64), nullable=True),
        sa.Column("state", sa.Enum(*_RUN_STATES, name="runstate"), nullable=False),
        sa.Column("outcome", sa.String(length=32), nullable=True),
        sa.Column("error", sa.String(length=2000), nullable=True),
        sa.Column("source", sa.String(length=500), nullable=False),
        sa.Column("acked_seq", sa.Integer(), nullable=False),
        sa.Column("n_samples", sa.Integer(), nullable=False),
        sa.Column("started_at", sa.DateTime(), nullable=False),
        sa.Column("ended_at", sa.DateTime(), nullable=True),
        sa.ForeignKeyConstraint(["trial_id"], ["trial.id"]),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("trial_id", "attempt", name="uq_robot_run_attempt"),
    )
    op.create_index("ix_robot_run_run_id", "robot_run", ["run_id"], unique=True)
    op.create_index("ix_robot_run_study_key", "robot_run", ["study_key"], unique=False)
    op.create_index("ix_robot_run_trial_id", "robot_run", ["trial_id"], unique=False)
    op.create_table(
        "telemetry_batch",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("run_pk", sa.Integer(), nullable=False),
        sa.Column("seq", sa.Integer(), nullable=False),
        sa.Column("n_samples", sa.Integer(), nullable=False),
        sa.Column("n_events", sa.Integer(), nullable=False),
        sa.Column("received_at", sa.DateTime(), nullable=False),
        sa.ForeignKeyConstraint(["run_pk"], ["robot_run.id"]),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("run_pk", "seq", name="uq_telemetry_batch_run_seq"),
    )
    op.create_table(
        "robot_sample",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("run_pk", sa.Integer(), nullable=False),
        sa.Column("k", sa.Integer(), nullable=False),
        sa.Column("t_s", sa.Float(), nullable=False),
        sa.Column("x_m", sa.Float(), nullable=False),
        sa.Column("y_m", sa.Float(), nullable=False),
        sa.Column("heading_rad", sa.Float(), nullable=False),
        sa.Column("vx_mps", sa.Float(), nullable=False),
        sa.Column("vy_mps", sa.Float(), nullable=False),
        sa.Column("cmd_a", sa.Float(), nullable=False),
        sa.Column("cmd_b", sa.Float(), nullable=False),
        sa.Column("cmd_kind", sa.String(length=16), nullable=False),
        sa.Column("step_ms", sa.Float(), nullable=True),
        sa.Column("extra", sa.LargeBinary(), nullable=False),
        sa.ForeignKeyConstraint(["run_pk"], ["robot_run.id"]),
        sa.PrimaryKeyConstraint("id"),
    )
    op.create_index("ix_robot_sample_run_k", "robot_sample", ["run_pk", "k"], unique=False)
    op.create_table(
        "robot_event",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("run_pk", sa.Integer(), nullable=False),
        sa.Column("t_s", sa.Float(), nullable=False),
        sa.Column("kind", sa.String(length=32), nullable=False),
        sa.Column("detail", sa.Text(), nullable=False),
        sa.ForeignKeyConstraint(["run_pk"], ["robot_run.id"]),
        sa.PrimaryKeyConstraint("id"),
    )
    op.create_index("ix_robot_event_run", "robot_event", ["run_pk"], unique=False)


def downgrade() -> None:
    op.drop_index("ix_robot_event_run", table_name="robot_event")
    op.drop_table("robot_event")
    op.drop_index("ix_robot_sample_run_k", table_name="robot_sample")
    op.drop_table("robot_sample")
    op.drop_table("telemetry_batch")
    for name in ("ix_robot_run_trial_id", "ix_robot_run_study_key", "ix_robot_run_run_id"):
        op.drop_index(name, table_name="robot_run")
    op.drop_table("robot_run")
    op.drop_index("ix_robot_settings_study_key", table_name="robot_settings")
    op.drop_table("robot_settings")
    if op.get_context().dialect.name == "postgresql":  # its enum type outlives the table
        op.execute("DROP TYPE IF EXISTS runstate")
