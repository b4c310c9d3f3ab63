"""Alarms are conditions: a count, when last seen, one episode per raise; duplicate open rows folded.

Every existing alarm becomes one episode. The open rows (not both cleared and acknowledged) with the same
source, device, session, node, bus and code are folded into the oldest of them: its ``count`` is theirs, its
``last_seen_at`` their newest raise, its severity their worst, it is cleared (acknowledged) only if all of
them were, and the other rows are deleted (their raises stay as the keeper's episodes). Plain SQL only, so the
migration also renders offline for PostgreSQL. A downgrade drops the episodes and the new columns; folded
rows are not split again.

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-18 14:30:00.000000
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0003"
down_revision: str | None = "0002"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

_OPEN = "(a.cleared_at IS NULL OR a.acknowledged_at IS NULL)"
_SAME_CONDITION = (
    "b.source = a.source"
    " AND COALESCE(b.device_id, -1) = COALESCE(a.device_id, -1)"
    " AND COALESCE(b.session_id, -1) = COALESCE(a.session_id, -1)"
    " AND b.code = a.code"
    " AND COALESCE(b.node, -1) = COALESCE(a.node, -1)"
    " AND COALESCE(b.bus, '') = COALESCE(a.bus, '')"
    " AND (b.cleared_at IS NULL OR b.acknowledged_at IS NULL)"
)
_MEMBERS = "FROM alarms m JOIN alarm_fold f ON f.id = m.id WHERE f.keeper_id = alarms.id"
_ANY_UNCLEARED = f"EXISTS (SELECT 1 {_MEMBERS} AND m.cleared_at IS NULL)"
_ANY_UNACKNOWLEDGED = f"EXISTS (SELECT 1 {_MEMBERS} AND m.acknowledged_at IS NULL)"
_RANK = "CASE m.severity WHEN 'critical' THEN 2 WHEN 'warning' THEN 1 ELSE 0 END"


def upgrade() -> None:
    """Applies this revision."""
    with op.batch_alter_table("alarms", schema=None) as batch_op:
        batch_op.add_column(sa.Column("count", sa.Integer(), nullable=False, server_default="1"))
        batch_op.add_column(sa.Column("last_seen_at", sa.DateTime(timezone=True), nullable=True))
    op.execute("UPDATE alarms SET last_seen_at = raised_at")
    with op.batch_alter_table("alarms", schema=None) as batch_op:
        batch_op.alter_column("last_seen_at", existing_type=sa.DateTime(timezone=True), nullable=False)
        batch_op.alter_column("count", existing_type=sa.Integer(), server_default=None)

    op.create_table(
        "alarm_episodes",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("alarm_id", sa.Integer(), nullable=False),
        sa.Column("raised_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("cleared_at", sa.DateTime(timezone=True), nullable=True),
        sa.ForeignKeyConstraint(["alarm_id"], ["alarms.id"]),
        sa.PrimaryKeyConstraint("id"),
    )
    with op.batch_alter_table("alarm_episodes", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_alarm_episodes_alarm_id"), ["alarm_id"], unique=False)
    _fold_duplicates()


def _fold_duplicates() -> None:
    """Every alarm → one episode of its keeper; keepers take their group's totals; the others go."""
    op.create_table(
        "alarm_fold",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("keeper_id", sa.Integer(), nullable=False),
        sa.PrimaryKeyConstraint("id"),
    )
    op.execute(
        "INSERT INTO alarm_fold (id, keeper_id) "
        f"SELECT a.id, (SELECT MIN(b.id) FROM alarms b WHERE {_SAME_CONDITION}) FROM alarms a WHERE {_OPEN}"
    )
    op.execute(f"INSERT INTO alarm_fold (id, keeper_id) SELECT a.id, a.id FROM alarms a WHERE NOT {_OPEN}")
    op.execute(
        "INSERT INTO alarm_episodes (alarm_id, raised_at, cleared_at) "
        "SELECT f.keeper_id, a.raised_at, a.cleared_at FROM alarms a JOIN alarm_fold f ON f.id = a.id "
        "ORDER BY f.keeper_id, a.raised_at, a.id"
    )
    op.execute(
        "UPDATE alarms SET "
        f"count = (SELECT COUNT(*) {_MEMBERS}), "
        f"last_seen_at = (SELECT MAX(m.raised_at) {_MEMBERS}), "
        f"severity = (SELECT CASE MAX({_RANK}) WHEN 2 THEN 'critical' WHEN 1 THEN 'warning' ELSE 'info' END "
        f"{_MEMBERS}), "
        f"cleared_at = CASE WHEN {_ANY_UNCLEARED} THEN NULL ELSE (SELECT MAX(m.cleared_at) {_MEMBERS}) END, "
        f"acknowledged_by_id = CASE WHEN {_ANY_UNACKNOWLEDGED} THEN NULL "
        f"ELSE (SELECT m.acknowledged_by_id {_MEMBERS} ORDER BY m.acknowledged_at DESC LIMIT 1) END, "
        f"acknowledged_at = CASE WHEN {_ANY_UNACKNOWLEDGED} THEN NULL "
        f"ELSE (SELECT MAX(m.acknowledged_at) {_MEMBERS}) END "
        "WHERE id IN (SELECT keeper_id FROM alarm_fold WHERE id <> keeper_id)"
    )
    op.execute("DELETE FROM alarms WHERE id IN (SELECT id FROM alarm_fold WHERE id <> keeper_id)")
    op.drop_table("alarm_fold")


def downgrade() -> None:
    """Reverts this revision (folded duplicates stay folded)."""
    with op.batch_alter_table("alarm_episodes", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_alarm_episodes_alarm_id"))
    op.drop_table("alarm_episodes")
    with op.batch_alter_table("alarms", schema=None) as batch_op:
        batch_op.drop_column("last_seen_at")
        batch_op.drop_column("count")
