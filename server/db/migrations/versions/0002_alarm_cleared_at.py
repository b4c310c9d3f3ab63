"""Alarms: when the device reported the condition cleared.

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-15 10:12:00.000000
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0002"
down_revision: str | None = "0001"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    """Applies this revision (existing alarms stay uncleared: NULL)."""
    with op.batch_alter_table("alarms", schema=None) as batch_op:
        batch_op.add_column(sa.Column("cleared_at", sa.DateTime(timezone=True), nullable=True))


def downgrade() -> None:
    """Reverts this revision."""
    with op.batch_alter_table("alarms", schema=None) as batch_op:
        batch_op.drop_column("cleared_at")
