"""Device (bridge) models and the outbox commands a bridge fetches."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field

from server.db.models import CommandKind, CommandState
from server.schemas.common import IdentifierText, Name


class DeviceCreate(BaseModel):
    """A new bridge registration (admin only)."""

    name: Name
    serial: Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.:-]+$"), IdentifierText]


class DevicePublic(BaseModel):
    """A registered bridge (never its token)."""

    model_config = ConfigDict(from_attributes=True)

    id: int
    name: str
    serial: str
    created_at: datetime
    revoked_at: datetime | None


class DeviceCreatedPublic(DevicePublic):
    """A new registration with its token, shown this once (only its hash is stored)."""

    token: str = Field(description="Send as the X-Device-Token header; shown only once.")


class DevicesPublic(BaseModel):
    """A page of devices."""

    data: list[DevicePublic]
    count: int


class DeviceCommandPublic(BaseModel):
    """A command waiting in the outbox for the device."""

    model_config = ConfigDict(from_attributes=True)

    id: int
    session_id: int
    kind: CommandKind
    priority: int = Field(description="Lower first; STOP is 0.")
    payload: dict[str, Any] = Field(description="Device units: assistance fractions, gait_period_s.")
    setting_change_id: int | None
    state: CommandState
    created_at: datetime
    acked_at: datetime | None


class DeviceCommandsPublic(BaseModel):
    """The device's pending commands, most urgent first."""

    data: list[DeviceCommandPublic]
    count: int


class DeviceLinkPublic(BaseModel):
    """The device's link to this server and what its bridge last reported."""

    device_id: int
    state: str = Field(
        description="connected, disconnected, lost, or never (no link since the server started)"
    )
    batches: int = Field(description="telemetry batches received since the server started")
    samples: int = Field(description="1 kHz samples in them")
    decode_errors: int
    sequence_gaps: int
    lost_batches: int
    connections: int
    bridge_status: dict[str, Any] | None = Field(description="the bridge's latest status snapshot")
