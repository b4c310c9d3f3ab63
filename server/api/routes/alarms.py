"""Alarms: listed by session or device; acknowledged by therapists and admins; never deleted."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path, Query

from server.api.deps import ClockDep, CurrentUser, SessionDep, TherapistUser
from server.db.repositories import AlarmRepository
from server.errors import NotFoundError
from server.schemas.alarms import AlarmPublic, AlarmsPublic
from server.schemas.common import MAX_ID
from server.services import alarms

router = APIRouter(prefix="/alarms", tags=["alarms"])

AlarmId = Annotated[int, Path(ge=1, le=MAX_ID)]
FilterId = Annotated[int | None, Query(ge=1, le=MAX_ID)]


@router.get("")
def list_alarms(
    db: SessionDep,
    _user: CurrentUser,
    session_id: FilterId = None,
    device_id: FilterId = None,
    unacknowledged: bool = False,
    active: Annotated[bool, Query(description="Only alarms not cleared (raised and still on).")] = False,
    offset: Annotated[int, Query(ge=0, le=MAX_ID)] = 0,
    limit: Annotated[int, Query(ge=1, le=500)] = 100,
) -> AlarmsPublic:
    """Alarms, newest first, filtered by session, device, acknowledgement or whether still active."""
    rows, count = alarms.list_alarms(
        db,
        session_id=session_id,
        device_id=device_id,
        unacknowledged=unacknowledged,
        active=active,
        offset=offset,
        limit=limit,
    )
    return AlarmsPublic(data=[AlarmPublic.model_validate(row) for row in rows], count=count)


@router.get("/{alarm_id}")
def read_alarm(alarm_id: AlarmId, db: SessionDep, _user: CurrentUser) -> AlarmPublic:
    """One alarm."""
    alarm = AlarmRepository(db).get(alarm_id)
    if alarm is None:
        raise NotFoundError("alarm", alarm_id)
    return AlarmPublic.model_validate(alarm)


@router.post("/{alarm_id}/ack")
def acknowledge_alarm(alarm_id: AlarmId, db: SessionDep, clock: ClockDep, user: TherapistUser) -> AlarmPublic:
    """Acknowledges an alarm (who, when); acknowledging again keeps the first acknowledgement."""
    return AlarmPublic.model_validate(alarms.acknowledge(db, clock, user, alarm_id))
