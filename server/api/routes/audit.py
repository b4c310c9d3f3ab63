"""The audit trail, read-only, for admins."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query

from server.api.deps import AdminUser, SessionDep
from server.db.repositories import AuditRepository
from server.schemas.audit import AuditEntriesPublic, AuditEntryPublic
from server.schemas.common import MAX_ID, UtcDatetime

router = APIRouter(prefix="/audit", tags=["audit"])

FilterId = Annotated[int | None, Query(ge=1, le=MAX_ID)]


@router.get("")
def list_audit_entries(
    db: SessionDep,
    _admin: AdminUser,
    session_id: FilterId = None,
    user_id: FilterId = None,
    since: Annotated[UtcDatetime | None, Query(description="Entries at or after this time.")] = None,
    until: Annotated[UtcDatetime | None, Query(description="Entries before this time.")] = None,
    offset: Annotated[int, Query(ge=0, le=MAX_ID)] = 0,
    limit: Annotated[int, Query(ge=1, le=500)] = 100,
) -> AuditEntriesPublic:
    """Audit entries, newest first, filtered by session, user and time (admin)."""
    rows, count = AuditRepository(db).search(
        session_id=session_id, user_id=user_id, since=since, until=until, offset=offset, limit=limit
    )
    return AuditEntriesPublic(data=[AuditEntryPublic.model_validate(row) for row in rows], count=count)
