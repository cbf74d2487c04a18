"""temperature and like units: a test's temperature; an actuator's model, coefficients, fleet value

Revision ID: 0008
Revises: 0007
Create Date: 2026-12-16 19:10:00
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0008"
down_revision: str | None = "0007"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.add_column("tests", sa.Column("temperature_c", sa.Float(), nullable=True))
    with op.batch_alter_table("actuators") as batch:
        batch.add_column(sa.Column("model", sa.String(length=64), nullable=True))
        batch.add_column(sa.Column("thermal", sa.JSON(), nullable=True))
        batch.add_column(sa.Column("fleet_value", sa.JSON(), nullable=True))
        batch.add_column(sa.Column("outlier", sa.JSON(), nullable=True))
        batch.create_index("ix_actuators_model", ["model"])


def downgrade() -> None:
    # in place: a batch copy drops actuators, which (foreign keys on) deletes all their rows' children
    with op.batch_alter_table("actuators", recreate="never") as batch:
        batch.drop_index("ix_actuators_model")
        batch.drop_column("outlier")
        batch.drop_column("fleet_value")
        batch.drop_column("thermal")
        batch.drop_column("model")
    op.drop_column("tests", "temperature_c")
