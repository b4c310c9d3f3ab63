"""The device link's database work: blocking calls, run on a worker thread, never on the event loop.

Each function opens its own session and returns plain values (no ORM rows cross threads).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

from sqlalchemy.orm import Session, sessionmaker

from cowalk.link_protocol import Ack, AlarmReport, Command, DeviceState
from server.core.clock import Clock
from server.db.models import AlarmSeverity, Device
from server.db.repositories import TherapySessionRepository
from server.errors import NotAuthenticatedError, NotFoundError
from server.schemas.alarms import DeviceAlarmCreate
from server.services import alarms, command_outcomes, commands, devices
from server.services.command_outcomes import Event
from server.services.commands import wire_command

logger = logging.getLogger(__name__)

SessionFactory = sessionmaker[Session]
REFUSED_MESSAGE_ALARM_CODE = 0xFF23
"""Server alarm: the bridge sent a message the server refused (an impossible value, a wrong shape)."""
LINK_SILENT_ALARM_CODE = 0x8130
"""CiA 301 "life guard / heartbeat error": the server's alarm for a silent device link."""


@dataclass(frozen=True)
class DeviceRef:
    """The authenticated device of a link: id and serial."""

    id: int
    serial: str


def authenticate(factory: SessionFactory, token: str | None) -> DeviceRef | None:
    """The device owning ``token``, or None (missing, unknown or revoked)."""
    if not token:
        return None
    with factory() as db:
        try:
            device = devices.authenticate_device(db, token)
        except NotAuthenticatedError:
            return None
        return DeviceRef(device.id, device.serial)


def deliverable(
    factory: SessionFactory, clock: Clock, device_id: int, skip: frozenset[int]
) -> list[Command] | None:
    """The device's commands to send now (STOP first, then in the order accepted), except ``skip``.

    Returns:
        The commands, or None if the device was deleted or its token revoked (the link must end).
    """
    with factory() as db:
        device = db.get(Device, device_id)
        if device is None or device.revoked_at is not None:
            return None
        now = clock()
        return [wire_command(c, now) for c in commands.deliverable(db, device_id, now) if c.id not in skip]


def mark_sent(factory: SessionFactory, clock: Clock, command_ids: list[int]) -> None:
    """Notes that these commands went out (past its deadline a sent command is UNANSWERED, not EXPIRED)."""
    with factory() as db:
        command_outcomes.mark_sent(db, clock, command_ids)


def settle_ack(factory: SessionFactory, clock: Clock, device_id: int, ack: Ack) -> list[Event]:
    """The device's answer to a command (``command_outcomes.settle_ack``); returns the hub events."""
    with factory() as db:
        return command_outcomes.settle_ack(db, clock, device_id, ack)


def reconcile(factory: SessionFactory, clock: Clock, device_id: int, report: DeviceState) -> list[Event]:
    """The device's own report of what it does (``command_outcomes.reconcile``); returns the hub events."""
    with factory() as db:
        return command_outcomes.reconcile(db, clock, device_id, report)


def expire_due(factory: SessionFactory, clock: Clock) -> list[tuple[int, Event]]:
    """Settles the commands past their deadline (``command_outcomes.expire_due``)."""
    with factory() as db:
        return command_outcomes.expire_due(db, clock)


def store_alarm(factory: SessionFactory, clock: Clock, device_id: int, report: AlarmReport) -> int:
    """Stores a raised device alarm against the device's active session; returns the alarm's id."""
    with factory() as db:
        device = db.get(Device, device_id)
        if device is None:
            raise NotFoundError("device", device_id)
        return alarms.report_device_alarm(db, clock, device, alarm_data(report)).id


@dataclass(frozen=True)
class ClearedRef:
    """A stored clear: the alarms cleared (oldest first) and whether a raise was on record."""

    alarm_ids: tuple[int, ...]
    matched: bool


def clear_alarm(factory: SessionFactory, clock: Clock, device_id: int, report: AlarmReport) -> ClearedRef:
    """Marks the device's matching raised alarms cleared (``alarms.clear_device_alarm``)."""
    with factory() as db:
        device = db.get(Device, device_id)
        if device is None:
            raise NotFoundError("device", device_id)
        cleared = alarms.clear_device_alarm(db, clock, device, alarm_data(report))
        return ClearedRef(tuple(alarm.id for alarm in cleared.alarms), cleared.matched)


def alarm_data(report: AlarmReport) -> DeviceAlarmCreate:
    return DeviceAlarmCreate(
        code=report.code,
        node=report.node,
        bus=report.bus,
        text=report.text,
        severity=AlarmSeverity(report.severity),
    )


def clear_link_silent(factory: SessionFactory, clock: Clock, device: DeviceRef) -> list[int]:
    """Clears the device's "device link silent" alarms (its link is back); returns their ids, oldest first."""
    with factory() as db:
        cleared = alarms.clear_server_alarms(db, clock, device_id=device.id, code=LINK_SILENT_ALARM_CODE)
        return [alarm.id for alarm in cleared]


def raise_link_silent(
    factory: SessionFactory, clock: Clock, device: DeviceRef, silent_s: float
) -> tuple[int, int | None]:
    """Raises the "device link silent" alarm against the device's active session.

    Returns:
        ``(alarm_id, session_id)``.
    """
    with factory() as db:
        session = TherapySessionRepository(db).active_on_device(device.id)
        session_id = session.id if session else None
        alarm = alarms.raise_server_alarm(
            db,
            clock,
            code=LINK_SILENT_ALARM_CODE,
            text=(
                f"Device link silent: nothing from device {device.serial} for {silent_s:.1f} s. "
                "The device keeps its last settings; check the bridge and the network."
            ),
            severity=AlarmSeverity.CRITICAL,
            device_id=device.id,
            session_id=session_id,
        )
        return alarm.id, session_id


def raise_refused_message(factory: SessionFactory, clock: Clock, device: DeviceRef, why: str) -> int:
    """Raises (or counts) the "refused message" warning against the device's active session; its id."""
    with factory() as db:
        session = TherapySessionRepository(db).active_on_device(device.id)
        alarm = alarms.raise_server_alarm(
            db,
            clock,
            code=REFUSED_MESSAGE_ALARM_CODE,
            text=(
                f"Device {device.serial} sent a message the server refused ({why[:300]}). What the screen "
                "shows of the device may be incomplete; check the bridge and the device."
            ),
            severity=AlarmSeverity.WARNING,
            device_id=device.id,
            session_id=session.id if session else None,
        )
        return alarm.id
