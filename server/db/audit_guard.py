"""Makes the audit trail append-only in the ORM (the migration adds database triggers as well)."""

from __future__ import annotations

from typing import Any

from sqlalchemy import event
from sqlalchemy.orm import ORMExecuteState, Session

from server.db.models import AuditEntry
from server.errors import AuditTamperError

AUDIT_TABLE = AuditEntry.__tablename__


def _refuse_changed_entries(session: Session, _context: Any, _instances: Any) -> None:
    for obj in session.deleted:
        if isinstance(obj, AuditEntry):
            raise AuditTamperError(f"audit entry {obj.id} cannot be deleted: the audit trail is append-only")
    for obj in session.dirty:
        if isinstance(obj, AuditEntry) and session.is_modified(obj):
            raise AuditTamperError(f"audit entry {obj.id} cannot be changed: the audit trail is append-only")


def _refuse_bulk_statements(state: ORMExecuteState) -> None:
    if not (state.is_update or state.is_delete):
        return
    mapper = state.bind_mapper
    table = getattr(state.statement, "table", None)
    if (mapper is not None and mapper.class_ is AuditEntry) or getattr(table, "name", None) == AUDIT_TABLE:
        raise AuditTamperError("UPDATE/DELETE on the audit trail is refused: it is append-only")


def install_audit_guard() -> None:
    """Registers the ORM listeners on every ``Session`` (idempotent)."""
    if not event.contains(Session, "before_flush", _refuse_changed_entries):
        event.listen(Session, "before_flush", _refuse_changed_entries)
    if not event.contains(Session, "do_orm_execute", _refuse_bulk_statements):
        event.listen(Session, "do_orm_execute", _refuse_bulk_statements)
