"""The JSON text frames of the bridge link as the server reads and writes them (kinds in ``cowalk.wire``).

Bridge → server: ``hello``, ``status``, ``alarm``, ``ack``, ``ping``/``pong``. Server → bridge: ``welcome``,
``command``, ``ping``/``pong``, ``error``. Binary frames are ``cowalk.wire`` telemetry batches.
"""

from __future__ import annotations

import json
from typing import Annotated, Any, Literal, TypeVar

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from cowalk.wire import MessageType
from server.db.models import AlarmSeverity
from server.device_link.errors import LinkProtocolError
from server.schemas.common import IdentifierText

ModelT = TypeVar("ModelT", bound=BaseModel)

MAX_COLUMNS = 256
"""More columns than any sample layout has: a ``hello`` naming more is refused."""


class _Message(BaseModel):
    model_config = ConfigDict(extra="ignore")


class Hello(_Message):
    """The bridge's first message on a connection."""

    type: Literal[MessageType.HELLO]
    protocol_version: int = Field(description="``cowalk.wire.PROTOCOL_VERSION`` the bridge speaks.")
    serial: str | None = Field(
        default=None,
        max_length=64,
        description="The device's serial; if given, must be the token's device's.",
    )
    columns: Annotated[
        list[Annotated[str, Field(max_length=64)]], Field(min_length=1, max_length=MAX_COLUMNS)
    ]
    rate_hz: float = Field(gt=0, le=10_000, description="Sample rate of the telemetry batches, in Hz.")


class AppliedValues(_Message):
    """What the device reports it applies (read back from the controller), in device units."""

    assistance_left: float = Field(ge=0.0, le=1.0, description="Fraction 0-1.")
    assistance_right: float = Field(ge=0.0, le=1.0, description="Fraction 0-1.")
    gait_period_s: float = Field(ge=0.1, le=60.0, description="Gait period in s.")
    walking: bool | None = None


class Ack(_Message):
    """The bridge's answer to a ``command``: done (with the read-back) or not (with the reason)."""

    type: Literal[MessageType.ACK]
    id: int = Field(ge=1, description="The command's id.")
    ok: bool
    applied: AppliedValues | None = None
    error: str | None = Field(default=None, max_length=512)
    expired: bool = Field(default=False, description="Received too late: acknowledged, not applied.")


class AlarmReport(_Message):
    """An alarm raised or cleared on the device's buses."""

    type: Literal[MessageType.ALARM]
    state: Literal["raised", "cleared"]
    code: int = Field(ge=0, le=0xFFFF)
    node: int | None = Field(default=None, ge=0, le=127)
    bus: Annotated[str, IdentifierText] | None = Field(default=None, max_length=32)
    text: str | None = Field(default=None, max_length=512)
    severity: AlarmSeverity = AlarmSeverity.WARNING


def parse_text(text: str) -> dict[str, Any]:
    """A text frame as a JSON object with a known ``type``.

    Raises:
        LinkProtocolError: not JSON, not an object, or an unknown ``type``.
    """
    try:
        message = json.loads(text)
    except ValueError as error:
        raise LinkProtocolError(f"expected a JSON text frame, got {text[:60]!r}") from error
    if not isinstance(message, dict):
        raise LinkProtocolError(f"expected a JSON object, got {type(message).__name__}")
    kinds = {kind.value for kind in MessageType}
    if message.get("type") not in kinds:
        raise LinkProtocolError(f"expected a type among {sorted(kinds)}, got {message.get('type')!r}")
    return message


def validate(model: type[ModelT], message: dict[str, Any]) -> ModelT:
    """``message`` as ``model``.

    Raises:
        LinkProtocolError: the fields do not match (the first problem named).
    """
    try:
        return model.model_validate(message)
    except ValidationError as error:
        first = error.errors()[0]
        where = ".".join(str(part) for part in first["loc"])
        raise LinkProtocolError(f"bad {message.get('type')} message: {where}: {first['msg']}") from error


def text_frame(message_type: MessageType, /, **fields: Any) -> str:
    """A text frame of ``message_type`` with ``fields``."""
    return json.dumps({"type": message_type.value, **fields}, allow_nan=False)
