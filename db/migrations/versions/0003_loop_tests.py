"""loop tests: closed-loop identification records (ema.loop/1)

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-16 16:30:00
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

import db.models

revision: str = "0003"
down_revision: str | None = "0002"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "loop_tests",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("test_uid", sa.String(length=36), nullable=False),
        sa.Column("actuator_pk", sa.Integer(), nullable=False),
        sa.Column("started_at", db.models.UTCDateTime(timezone=True), nullable=False),
        sa.Column("received_at", db.models.UTCDateTime(timezone=True), nullable=False),
        sa.Column("uploaded_by", sa.String(length=100), nullable=False),
        sa.Column("digest", sa.String(length=64), nullable=False),
        sa.Column("sample_rate_hz", sa.Float(), nullable=True),
        sa.Column("n_samples", sa.Integer(), nullable=False),
        sa.Column("force_per_unit", sa.Float(), nullable=False),
        sa.Column("accepted", sa.Boolean(), nullable=False),
        sa.Column("reasons", sa.JSON(), nullable=False),
        sa.Column("fit_position", sa.Float(), nullable=True),
        sa.Column("p_mass_kg", sa.Float(), nullable=True),
        sa.Column("p_viscous_Ns_per_m", sa.Float(), nullable=True),
        sa.Column("p_coulomb_N", sa.Float(), nullable=True),
        sa.Column("p_offset_N", sa.Float(), nullable=True),
        sa.Column("s_mass_kg", sa.Float(), nullable=True),
        sa.Column("s_viscous_Ns_per_m", sa.Float(), nullable=True),
        sa.Column("s_coulomb_N", sa.Float(), nullable=True),
        sa.Column("s_offset_N", sa.Float(), nullable=True),
        sa.Column("diagnostics", sa.JSON(), nullable=False),
        sa.ForeignKeyConstraint(["actuator_pk"], ["actuators.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("test_uid"),
    )
    with op.batch_alter_table("loop_tests", schema=None) as batch_op:
        batch_op.create_index("ix_loop_tests_actuator_started", ["actuator_pk", "started_at"], unique=False)


def downgrade() -> None:
    with op.batch_alter_table("loop_tests", schema=None) as batch_op:
        batch_op.drop_index("ix_loop_tests_actuator_started")
    op.drop_table("loop_tests")
