"""Alarm models."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field

from server.db.models import AlarmSeverity, AlarmSource
from server.schemas.common import DbId, IdentifierText, Text


class DeviceAlarmCreate(BaseModel):
    """An alarm the device reports (e.g. a CANopen EMCY)."""

    code: Annotated[int, Field(ge=0, le=0xFFFF, description="EMCY error code (CiA 301).")]
    node: Annotated[int, Field(ge=0, le=127, description="CANopen node id.")] | None = None
    bus: Annotated[Text, Field(max_length=32), IdentifierText] | None = None
    text: Annotated[Text, Field(max_length=512)] | None = Field(
        default=None, description="Plain-language text; absent: the known text for the code."
    )
    severity: AlarmSeverity = AlarmSeverity.WARNING
    session_id: DbId | None = Field(default=None, description="Absent: the device's active session.")


class AlarmPublic(BaseModel):
    """An alarm, its acknowledgement and (device alarms) when the device reported it cleared."""

    model_config = ConfigDict(from_attributes=True)

    id: int
    source: AlarmSource
    device_id: int | None
    session_id: int | None
    code: int
    node: int | None
    bus: str | None
    text: str
    severity: AlarmSeverity
    raised_at: datetime
    acknowledged_by_id: int | None
    acknowledged_at: datetime | None
    cleared_at: datetime | None = Field(
        description="When the condition was reported gone (UTC): by the device for its alarms, by the server "
        "when the device link came back for a link-silent alarm; null: still active."
    )


class AlarmsPublic(BaseModel):
    """A page of alarms, newest first."""

    data: list[AlarmPublic]
    count: int
