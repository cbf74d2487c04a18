"""live loops: which actuators each gateway runs closed loop (for the dashboard's live view)

Revision ID: 0009
Revises: 0008
Create Date: 2026-12-16 20:00:00
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

import db.models

revision: str = "0009"
down_revision: str | None = "0008"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

UTC = db.models.UTCDateTime(timezone=True)


def upgrade() -> None:
    op.create_table(
        "live_loops",
        sa.Column("key_id", sa.Integer(), nullable=False),
        sa.Column("actuator_id", sa.String(length=64), nullable=False),
        sa.Column("gateway", sa.String(length=200), nullable=False),
        sa.Column("reported_at", UTC, nullable=False),
        sa.Column("expires_at", UTC, nullable=False),
        sa.PrimaryKeyConstraint("key_id", "actuator_id"),
    )
    op.create_index("ix_live_loops_actuator_id", "live_loops", ["actuator_id"])
    op.create_index("ix_live_loops_expires_at", "live_loops", ["expires_at"])


def downgrade() -> None:
    op.drop_index("ix_live_loops_expires_at", table_name="live_loops")
    op.drop_index("ix_live_loops_actuator_id", table_name="live_loops")
    op.drop_table("live_loops")
