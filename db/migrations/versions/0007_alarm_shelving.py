"""alarms: shelving (until, by whom, why) and escalation of unacknowledged alarms

Revision ID: 0007
Revises: 0006
Create Date: 2026-12-16 19:20:00
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

import db.models

revision: str = "0007"
down_revision: str | None = "0006"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

UTC = db.models.UTCDateTime(timezone=True)


def upgrade() -> None:
    with op.batch_alter_table("alarms", schema=None) as batch_op:
        batch_op.add_column(sa.Column("shelved_until", UTC, nullable=True))
        batch_op.add_column(sa.Column("shelved_at", UTC, nullable=True))
        batch_op.add_column(sa.Column("shelved_by", sa.String(length=100), nullable=True))
        batch_op.add_column(sa.Column("shelve_reason", sa.Text(), nullable=True))
        batch_op.add_column(
            sa.Column("escalation_level", sa.Integer(), nullable=False, server_default=sa.text("0"))
        )
        batch_op.add_column(sa.Column("escalation_since", UTC, nullable=True))
        batch_op.add_column(sa.Column("escalated_at", UTC, nullable=True))
        batch_op.create_index("ix_alarms_shelved_until", ["shelved_until"], unique=False)
    # Open, unacknowledged alarms from before: their escalation clock starts at their last change.
    op.execute("UPDATE alarms SET escalation_since = updated_at WHERE state = 'active_unacknowledged'")


def downgrade() -> None:
    # in place: a batch copy drops alarms, which (foreign keys on) deletes their events
    with op.batch_alter_table("alarms", schema=None, recreate="never") as batch_op:
        batch_op.drop_index("ix_alarms_shelved_until")
        for column in (
            "escalated_at",
            "escalation_since",
            "escalation_level",
            "shelve_reason",
            "shelved_by",
            "shelved_at",
            "shelved_until",
        ):
            batch_op.drop_column(column)
