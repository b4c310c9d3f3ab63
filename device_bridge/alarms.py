"""Alarms the bridge raises (EMCY, lost heartbeats, its own lateness) and the book of the active ones."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from enum import Enum

logger = logging.getLogger(__name__)


class AlarmSource(Enum):
    """What raised an alarm."""

    EMCY = "emcy"
    HEARTBEAT = "heartbeat"
    BRIDGE = "bridge"
    """The bridge itself (e.g. it falls behind the buses)."""


@dataclass(frozen=True)
class Alarm:
    """One active alarm.

    Attributes:
        code: CiA 301 emergency error code (a lost heartbeat uses 0x8130, "heartbeat error").
        node: node id the alarm is about.
        bus: bus name (``right`` or ``left``; ``both`` for the bridge's own lateness).
        register: CiA 301 error register (0x1001) from the EMCY frame; None for a lost heartbeat.
        time_s: bridge clock when it was raised, in s.
        text: plain-language text for the therapist.
        source: EMCY frame or heartbeat consumer.
        manufacturer: the EMCY frame's five manufacturer-specific bytes (empty for a lost heartbeat).
    """

    code: int
    node: int
    bus: str
    register: int | None
    time_s: float
    text: str
    source: AlarmSource
    manufacturer: bytes = b""


class AlarmBook:
    """The active alarms, at most one per (source, bus, node, code); raising one again refreshes it."""

    def __init__(self) -> None:
        self._active: dict[tuple[AlarmSource, str, int, int], Alarm] = {}
        self.raised_total = 0
        """Alarms raised since the start (repeats of an active one not counted)."""

    def raise_alarm(self, alarm: Alarm) -> None:
        """Add an alarm (logged once when it becomes active)."""
        key = (alarm.source, alarm.bus, alarm.node, alarm.code)
        if key not in self._active:
            self.raised_total += 1
            logger.warning(
                "alarm on %s bus node %s: 0x%04X %s", alarm.bus, alarm.node, alarm.code, alarm.text
            )
        self._active[key] = alarm

    def clear(self, bus: str, node: int, source: AlarmSource) -> list[Alarm]:
        """Remove every alarm of one node from one source; returns the cleared ones."""
        keys = [k for k in self._active if k[0] is source and k[1] == bus and k[2] == node]
        cleared = [self._active.pop(k) for k in keys]
        for alarm in cleared:
            logger.info("alarm cleared on %s bus node %s: 0x%04X", bus, node, alarm.code)
        return cleared

    def active(self) -> tuple[Alarm, ...]:
        """The active alarms, oldest first."""
        return tuple(sorted(self._active.values(), key=lambda a: a.time_s))
