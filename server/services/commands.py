"""The seam between the clinic's rules and the device link: ``DeviceCommandSink`` and its outbox."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol

from sqlalchemy.orm import Session

from server.core.clock import Clock
from server.db.models import CommandKind, CommandState, Device, DeviceCommand, SettingChange
from server.db.repositories import DeviceCommandRepository
from server.errors import NotFoundError

STOP_PRIORITY = 0
"""Delivered before anything else."""
NORMAL_PRIORITY = 10


class DeviceCommandSink(Protocol):
    """Where the server hands commands for a device (an outbox table today; a broker later).

    Implementations must make the command durable as part of the caller's transaction, or
    deliver it only after that transaction commits.
    """

    def send_settings(self, device_id: int, session_id: int, change: SettingChange) -> None:
        """Asks the device to apply ``change``'s requested values."""

    def send_transition(
        self, device_id: int, session_id: int, kind: CommandKind, payload: dict[str, Any]
    ) -> None:
        """Asks the device to start, pause or resume the session."""

    def send_stop(self, device_id: int, session_id: int) -> None:
        """Asks the device to stop the session, ahead of every other command."""


def settings_payload(change: SettingChange) -> dict[str, Any]:
    """A change's requested values in device units (the fields of ``DeviceSettings``)."""
    return {
        "change_id": change.id,
        "assistance_left": change.requested_assistance_left,
        "assistance_right": change.requested_assistance_right,
        "gait_period_s": change.requested_gait_period_s,
    }


class OutboxCommandSink:
    """``DeviceCommandSink`` writing rows of ``device_commands`` in the caller's transaction.

    The bridge link fetches them (``pending``) and acknowledges them (``ack``).
    """

    def __init__(self, db: Session, clock: Clock) -> None:
        self.db = db
        self.clock = clock

    def _enqueue(
        self,
        device_id: int,
        session_id: int,
        kind: CommandKind,
        priority: int,
        payload: dict[str, Any],
        change_id: int | None = None,
    ) -> None:
        DeviceCommandRepository(self.db).add(
            DeviceCommand(
                device_id=device_id,
                session_id=session_id,
                kind=kind,
                priority=priority,
                payload=payload,
                setting_change_id=change_id,
                state=CommandState.PENDING,
                created_at=self.clock(),
            )
        )

    def send_settings(self, device_id: int, session_id: int, change: SettingChange) -> None:
        """Queues a SETTINGS command."""
        self._enqueue(
            device_id, session_id, CommandKind.SETTINGS, NORMAL_PRIORITY, settings_payload(change), change.id
        )

    def send_transition(
        self, device_id: int, session_id: int, kind: CommandKind, payload: dict[str, Any]
    ) -> None:
        """Queues a START, PAUSE or RESUME command."""
        self._enqueue(device_id, session_id, kind, NORMAL_PRIORITY, payload)

    def send_stop(self, device_id: int, session_id: int) -> None:
        """Queues a STOP command at the highest priority."""
        self._enqueue(device_id, session_id, CommandKind.STOP, STOP_PRIORITY, {})


def pending_commands(db: Session, device: Device, limit: int = 100) -> Sequence[DeviceCommand]:
    """The device's unacknowledged commands, STOP first, then oldest first."""
    return DeviceCommandRepository(db).pending_for_device(device.id, limit)


def ack_command(db: Session, clock: Clock, device: Device, command_id: int) -> DeviceCommand:
    """Marks one of the device's commands as received (idempotent) and commits.

    Raises:
        NotFoundError: unknown command, or one addressed to another device.
    """
    command = DeviceCommandRepository(db).get(command_id)
    if command is None or command.device_id != device.id:
        raise NotFoundError("command", command_id)
    if command.state == CommandState.PENDING:
        command.state = CommandState.ACKED
        command.acked_at = clock()
        db.commit()
    return command
