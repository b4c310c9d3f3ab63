"""Commands with deadlines and outcomes; sessions that show what the device reports it does.

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-18 14:30:00.000000

Existing ACKED commands become APPLIED: the old outbox marked a command ACKED on any answer, and no record
says which answers were refusals (the setting changes' own states kept that).
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0004"
down_revision: str | None = "0003"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    """Applies this revision."""
    with op.batch_alter_table("device_commands", schema=None) as batch_op:
        batch_op.add_column(sa.Column("deadline_at", sa.DateTime(timezone=True), nullable=True))
        batch_op.add_column(sa.Column("sent_at", sa.DateTime(timezone=True), nullable=True))
        batch_op.add_column(sa.Column("error", sa.String(length=512), nullable=True))
    with op.batch_alter_table("setting_changes", schema=None) as batch_op:
        batch_op.add_column(sa.Column("error", sa.String(length=512), nullable=True))
    with op.batch_alter_table("therapy_sessions", schema=None) as batch_op:
        batch_op.add_column(sa.Column("pending_action", sa.String(length=16), nullable=True))
        batch_op.add_column(sa.Column("device_activity", sa.String(length=16), nullable=True))
        batch_op.add_column(sa.Column("device_halt_text", sa.String(length=512), nullable=True))
        batch_op.add_column(sa.Column("device_reported_at", sa.DateTime(timezone=True), nullable=True))
    op.execute("UPDATE device_commands SET state = 'APPLIED' WHERE state = 'ACKED'")


def downgrade() -> None:
    """Reverts this revision (every finished command becomes ACKED again)."""
    op.execute("UPDATE device_commands SET state = 'ACKED' WHERE state <> 'PENDING'")
    with op.batch_alter_table("therapy_sessions", schema=None) as batch_op:
        batch_op.drop_column("device_reported_at")
        batch_op.drop_column("device_halt_text")
        batch_op.drop_column("device_activity")
        batch_op.drop_column("pending_action")
    with op.batch_alter_table("setting_changes", schema=None) as batch_op:
        batch_op.drop_column("error")
    with op.batch_alter_table("device_commands", schema=None) as batch_op:
        batch_op.drop_column("error")
        batch_op.drop_column("sent_at")
        batch_op.drop_column("deadline_at")
