"""test requests of a kind: a perturbation test (``test``, as before) or a closed-loop test (``loop``)

Revision ID: 0010
Revises: 0009
Create Date: 2026-12-23 22:50:00
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0010"
down_revision: str | None = "0009"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    # every existing request asked for a perturbation test: the server default says so
    with op.batch_alter_table("test_requests") as batch:
        batch.add_column(sa.Column("kind", sa.String(length=8), nullable=False, server_default="test"))


def downgrade() -> None:
    # in place, as 0011's: a batch copy drops the table, which cascades to its children
    with op.batch_alter_table("test_requests", recreate="never") as batch:
        batch.drop_column("kind")
