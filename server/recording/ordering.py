"""``LogTimeMerger``: holds encoded messages back until nothing earlier can come, then hands them out in
log-time order (equal log times in the order they were pushed).

The recorder pushes everything it encodes (a block's 50 Hz review samples and poses at once, the
100-sample block message whose log time is its first sample only when the block is full, events when
they arrive) and releases up to a watermark: the earliest log time the samples still to come can have.
"""

from __future__ import annotations

import heapq
import itertools
from collections.abc import Iterable
from typing import NamedTuple


class EncodedMessage(NamedTuple):
    """One message to write.

    Attributes:
        topic: its channel.
        log_time_ns: its log time, ns since the epoch.
        payload: the JSON body.
        samples: full-rate samples it holds (counted once per block, on its first group's message).
    """

    topic: str
    log_time_ns: int
    payload: bytes
    samples: int = 0


class LogTimeMerger:
    """A min-heap of messages keyed on (log time, push order)."""

    def __init__(self) -> None:
        self._heap: list[tuple[int, int, EncodedMessage]] = []
        self._order = itertools.count()

    def __len__(self) -> int:
        return len(self._heap)

    def push(self, messages: Iterable[EncodedMessage]) -> None:
        """Holds messages until released."""
        for message in messages:
            heapq.heappush(self._heap, (message.log_time_ns, next(self._order), message))

    def release(self, watermark_ns: int | None) -> list[EncodedMessage]:
        """The held messages with log time up to ``watermark_ns`` (all for None), in log-time order."""
        out = []
        while self._heap and (watermark_ns is None or self._heap[0][0] <= watermark_ns):
            out.append(heapq.heappop(self._heap)[2])
        return out
