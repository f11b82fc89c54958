"""matching-simulation jobs may run the field robot's camera tracker (sim_job.camera)

Revision ID: 0010_simjob_camera
Revises: 0009_sample_cmd_nullable
Create Date: 2026-12-24 21:40:00

``sim_job.camera``: the job's sim field robot also has the simulated camera tracker
(``analysis.matching.MatchingConfig.camera``). Jobs stored before ran without it: false.
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0010_simjob_camera"
down_revision: str | None = "0009_sample_cmd_nullable"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.add_column("sim_job", sa.Column("camera", sa.Boolean(), nullable=False,
                                       server_default=sa.false()))


def downgrade() -> None:
    with op.batch_alter_table("sim_job") as batch:
        batch.drop_column("camera")
