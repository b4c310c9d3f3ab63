"""``DeviceTimeMap``: the device's own sample clock mapped onto the server's wall clock, for log times.

Every block arrives with its receive time (wall clock, ns since the epoch). The map is piecewise linear
in device time with one breakpoint per block: the block's last sample is put at the block's receive
time, so log times follow the wall clock whatever the device's speed (a loaded simulator at half real
time, a fast one) and a sample and an event of the same moment get the same log time to within the
link's jitter. The slope (wall seconds per device second) is kept within ``MIN_RATE`` .. ``MAX_RATE``:
the map never runs backwards, and a burst of blocks that arrive together is spread out rather than
stacked at one instant. The first block, and a device time that does not advance (the device
restarted), start a new segment anchored at the receive time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

MIN_RATE = 0.25
"""Least slope of the map, wall s per device s (a device four times faster than real time)."""
MAX_RATE = 4.0
"""Greatest slope of the map, wall s per device s (a device at a quarter of real time)."""


@dataclass(frozen=True)
class SyncPoint:
    """One breakpoint of the map (what ``/time_sync`` records).

    Attributes:
        device_time_s: the device's time of the block's last sample, s.
        receive_time_ns: when the block arrived (wall clock), ns since the epoch.
        log_time_ns: the log time given to that sample, ns since the epoch.
        rate: slope since the previous breakpoint, wall s per device s (1 at a new segment).
        anchored: a new segment starts here (first block, or the device time went back).
    """

    device_time_s: float
    receive_time_ns: int
    log_time_ns: int
    rate: float
    anchored: bool


class DeviceTimeMap:
    """Maps the device times of consecutive blocks onto non-decreasing log times."""

    def __init__(self) -> None:
        self._device_s: float | None = None
        self._log_ns: int | None = None
        self.segments = 0
        """Segments started so far."""

    @property
    def last_log_time_ns(self) -> int | None:
        """Log time of the last sample mapped (None before the first block)."""
        return self._log_ns

    def restart(self) -> None:
        """The next block starts a new segment (after a quiet spell: the old slope means nothing)."""
        self._device_s = None

    def map(
        self, device_time_s: FloatArray, receive_time_ns: int, floor_ns: int
    ) -> tuple[IntArray, SyncPoint]:
        """Log times of one block's samples.

        Args:
            device_time_s: the samples' device times, s (finite, normally increasing by one period).
            receive_time_ns: when the block arrived, ns since the epoch.
            floor_ns: no log time may be earlier than this (what the file already holds), ns.

        Returns:
            The samples' log times (non-decreasing, never below ``floor_ns`` or an earlier block's), and
            the block's breakpoint.
        """
        last_s = float(device_time_s[-1])
        previous_ns = floor_ns if self._log_ns is None else max(self._log_ns, floor_ns)
        if self._device_s is None or not last_s > self._device_s:
            end_ns = max(receive_time_ns, previous_ns)
            log_ns = end_ns - np.rint((last_s - device_time_s) * 1e9).astype(np.int64)
            rate, anchored = 1.0, True
            self.segments += 1
        else:
            span_ns = (last_s - self._device_s) * 1e9
            low_ns = previous_ns + round(MIN_RATE * span_ns)
            high_ns = previous_ns + round(MAX_RATE * span_ns)
            end_ns = min(max(receive_time_ns, low_ns), high_ns)
            fraction = np.clip((device_time_s - self._device_s) * 1e9 / span_ns, 0.0, 1.0)
            log_ns = previous_ns + np.rint(fraction * (end_ns - previous_ns)).astype(np.int64)
            rate, anchored = (end_ns - previous_ns) / span_ns, False
        log_ns = np.maximum.accumulate(np.maximum(log_ns, previous_ns))
        self._device_s, self._log_ns = last_s, int(log_ns[-1])
        point = SyncPoint(last_s, receive_time_ns, int(log_ns[-1]), rate, anchored)
        return log_ns, point
