"""current-driven tests: the input a test perturbed, and the results outside the six parameters

Revision ID: 0011
Revises: 0010
Create Date: 2026-12-23 22:40:00
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0011"
down_revision: str | None = "0010"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("tests") as batch:
        batch.add_column(sa.Column("input", sa.String(length=16), nullable=False, server_default="voltage"))
        batch.add_column(sa.Column("extra", sa.JSON(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("tests") as batch:
        batch.drop_column("extra")
        batch.drop_column("input")
