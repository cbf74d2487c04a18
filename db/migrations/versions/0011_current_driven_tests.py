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
    # Before 0011 every accepted test has all six parameters: a current-driven one (no R, L, Ke)
    # would break every read of its actuator there. Refuse rather than leave such rows behind.
    n = op.get_bind().scalar(sa.text("SELECT count(*) FROM tests WHERE input = 'current'"))
    if n:
        raise RuntimeError(
            f"cannot downgrade below 0011: {n} current-driven test(s) are stored, which revision "
            "0010 cannot read (no R, L, Ke); delete them first (DELETE FROM tests WHERE input = "
            "'current') or stay at 0011"
        )
    # Drop in place (SQLite has DROP COLUMN since 3.35): a batch copy of ``tests`` would drop the
    # table, and with the foreign keys on that deletes every re-analysis of it (ON DELETE CASCADE).
    with op.batch_alter_table("tests", recreate="never") as batch:
        batch.drop_column("extra")
        batch.drop_column("input")
