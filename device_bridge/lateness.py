"""The bridge's own lateness: how far behind the buses it handles their frames, as one alarm condition.

Measured without comparing clocks: a bus's receive queue holds what the bridge has not handled yet, so the
span of frame timestamps handled between two moments the queue was found empty is how far behind the bridge
was when it started on them (a starved process wakes to a queue as old as its sleep). The bridge clock must
agree: the time since the queue was last found empty bounds it too, so frames a slow simulated device sent
over a long stretch of wall time between two lock-step polls do not count (the interface's stamps and the
bridge clock may differ in epoch and, under a simulated bridge clock, in rate; neither is compared with the
other). Frames without a timestamp (0) tell nothing and are left out, as is the first backlog (nothing to
compare it with).

The condition is raised when the bridge was ``BEHIND_THRESHOLD_S`` or more behind, and cleared after it has
kept within ``CAUGHT_UP_S`` for ``CLEAR_AFTER_S`` of bridge time: one condition for a bad spell, not one per
late poll.
"""

from __future__ import annotations

import logging

from cowalk.can_layout import BRIDGE_NODE_ID, EMCY_BRIDGE_BEHIND
from device_bridge.alarms import Alarm, AlarmBook, AlarmSource

logger = logging.getLogger(__name__)

BEHIND_THRESHOLD_S = 0.2
"""Handling frames this late or later (close to the 0.25 s heartbeat timeout) raises the condition, in s."""
CAUGHT_UP_S = 0.05
"""Within this, the bridge counts as keeping up, in s."""
CLEAR_AFTER_S = 5.0
"""The condition clears after the bridge has kept up this long, in s of bridge time."""
ALL_BUSES = "both"
"""The condition's bus: the bridge handles both legs' buses in one loop."""


class LatenessMonitor:
    """Measures, per bus, how far behind the bridge handles frames, and keeps the one lateness condition.

    Args:
        alarms: where the condition goes.
        n_buses: buses, in index order.
        threshold_s: raise at this lateness, in s.
        clear_after_s: clear after keeping up this long, in s.
    """

    def __init__(
        self,
        alarms: AlarmBook,
        n_buses: int = 2,
        threshold_s: float = BEHIND_THRESHOLD_S,
        clear_after_s: float = CLEAR_AFTER_S,
    ) -> None:
        self.alarms = alarms
        self.threshold_s = threshold_s
        self.clear_after_s = clear_after_s
        self._first_s: list[float | None] = [None] * n_buses
        self._newest_s = [0.0] * n_buses
        self._caught_up_s: list[float | None] = [None] * n_buses
        self._late_at_s: float | None = None
        self.raised = False
        self.worst_s = 0.0
        """The largest lateness measured since the start, in s."""

    def on_frame(self, bus: int, frame_s: float) -> None:
        """A frame of ``bus`` stamped ``frame_s`` (0: unstamped) was handled."""
        if frame_s <= 0.0:
            return
        if self._first_s[bus] is None:
            self._first_s[bus] = frame_s
        self._newest_s[bus] = max(self._newest_s[bus], frame_s)

    def caught_up(self, bus: int, now_s: float) -> None:
        """The receive queue of ``bus`` was found empty at bridge time ``now_s``."""
        self._observe(bus, now_s)
        self._first_s[bus] = None
        self._caught_up_s[bus] = now_s

    def check(self, now_s: float) -> None:
        """Take in the backlogs still being worked through; clear the condition once kept up long enough."""
        for bus in range(len(self._first_s)):
            self._observe(bus, now_s)
        if self.raised and self._late_at_s is not None and now_s - self._late_at_s >= self.clear_after_s:
            self.raised = False
            self.alarms.clear(ALL_BUSES, BRIDGE_NODE_ID, AlarmSource.BRIDGE)
            logger.info("the bridge keeps up with the buses again")

    def _observe(self, bus: int, now_s: float) -> None:
        first, caught_up = self._first_s[bus], self._caught_up_s[bus]
        if first is None or caught_up is None:
            return
        behind_s = min(self._newest_s[bus] - first, now_s - caught_up)
        if behind_s < CAUGHT_UP_S:
            return
        self._late_at_s = now_s
        self.worst_s = max(self.worst_s, behind_s)
        if behind_s >= self.threshold_s and not self.raised:
            self.raised = True
            self.alarms.raise_alarm(self._alarm(behind_s, now_s))

    def _alarm(self, behind_s: float, now_s: float) -> Alarm:
        text = (
            "The bridge's computer is too busy: it handled the device's messages up to "
            f"{behind_s:.1f} s late, so the live view lags. Lost-node alarms still go by the messages' "
            "own times; the device itself is not affected."
        )
        return Alarm(EMCY_BRIDGE_BEHIND, BRIDGE_NODE_ID, ALL_BUSES, None, now_s, text, AlarmSource.BRIDGE)
