"""analysis versions: the method's version and settings on every test, staged re-analyses

Revision ID: 0006
Revises: 0005
Create Date: 2026-12-16 19:20:00
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

import db.models

revision: str = "0006"
down_revision: str | None = "0005"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

UTC = db.models.UTCDateTime(timezone=True)


def upgrade() -> None:
    # Every analysis stored so far was made before versioning: version "1", settings unknown.
    with op.batch_alter_table("tests") as batch:
        batch.add_column(
            sa.Column("analysis_version", sa.String(length=16), nullable=False, server_default="1")
        )
        batch.add_column(sa.Column("analysis_settings", sa.JSON(), nullable=True))
        batch.create_index("ix_tests_analysis_version", ["analysis_version"])
    params = [sa.Column(f"{kind}_{p}", sa.Float(), nullable=True) for kind in "ps" for p in db.models.PARAMS]
    op.create_table(
        "reanalyses",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("test_pk", sa.Integer(), nullable=False),
        sa.Column("analysis_version", sa.String(length=16), nullable=False),
        sa.Column("settings", sa.JSON(), nullable=True),
        sa.Column("state", sa.String(length=16), nullable=False),
        sa.Column("created_at", UTC, nullable=False),
        sa.Column("confirmed_at", UTC, nullable=True),
        sa.Column("accepted", sa.Boolean(), nullable=False),
        sa.Column("reasons", sa.JSON(), nullable=False),
        sa.Column("fit_current", sa.Float(), nullable=True),
        sa.Column("fit_speed", sa.Float(), nullable=True),
        sa.Column("fit_overall", sa.Float(), nullable=True),
        *params,
        sa.Column("diagnostics", sa.JSON(), nullable=False),
        sa.ForeignKeyConstraint(["test_pk"], ["tests.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("test_pk", "analysis_version", name="uq_reanalyses_test_version"),
    )
    op.create_index("ix_reanalyses_version_state", "reanalyses", ["analysis_version", "state"])


def downgrade() -> None:
    op.drop_index("ix_reanalyses_version_state", table_name="reanalyses")
    op.drop_table("reanalyses")
    with op.batch_alter_table("tests") as batch:
        batch.drop_index("ix_tests_analysis_version")
        batch.drop_column("analysis_settings")
        batch.drop_column("analysis_version")
