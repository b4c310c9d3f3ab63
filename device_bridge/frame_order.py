"""Frames of several buses merged into one stream in timestamp order, each bus's own order kept.

Each bus delivers its frames in order, but two buses drained one after the other interleave in time: the
recorder and the replay both hold each bus's frames in its own queue and hand on the oldest queue head.
A head may go when no bus can still deliver an older frame: every bus has delivered a frame at least as
new (the watermark), or it is older than the newest frame seen by more than a hold-back window (a silent
bus does not stall the stream).
"""

from __future__ import annotations

import collections
import logging
from collections.abc import Iterator

import can

logger = logging.getLogger(__name__)


class TimestampMerge:
    """Per-bus FIFO queues of frames merged by timestamp.

    Attributes:
        hold_back_s: how far behind the newest frame seen a frame is released even while a bus that has
            not caught up could still deliver an older one, in s.
        newest_s: the newest timestamp pushed so far, in s (-inf before the first frame).
    """

    def __init__(self, keys: tuple[int, ...], hold_back_s: float) -> None:
        """Args:
        keys: the buses (e.g. channel numbers), one queue each.
        hold_back_s: the hold-back window in s.
        """
        self.hold_back_s = hold_back_s
        self._queues: dict[int, collections.deque[can.Message]] = {k: collections.deque() for k in keys}
        self._latest_s = dict.fromkeys(keys, -float("inf"))
        self.newest_s = -float("inf")

    def push(self, key: int, msg: can.Message) -> None:
        """Queue a frame of bus ``key`` (after that bus's earlier frames)."""
        self._queues[key].append(msg)
        self._latest_s[key] = max(self._latest_s[key], msg.timestamp)
        self.newest_s = max(self.newest_s, msg.timestamp)

    def __len__(self) -> int:
        return sum(len(q) for q in self._queues.values())

    def watermark_s(self) -> float:
        """Frames at or before this time can go: every bus is past it, or it is a hold-back window old."""
        return max(min(self._latest_s.values()), self.newest_s - self.hold_back_s)

    def pop_ready(self, until_s: float | None = None) -> Iterator[tuple[int, can.Message]]:
        """``(key, frame)`` in timestamp order while the oldest queue head is at or before ``until_s``.

        Args:
            until_s: release limit in s; None: ``watermark_s()``. ``float("inf")`` empties every queue.
        """
        limit = self.watermark_s() if until_s is None else until_s
        queues = [(k, q) for k, q in self._queues.items()]
        while True:
            best: tuple[int, collections.deque[can.Message]] | None = None
            for key, queue in queues:
                if queue and (best is None or queue[0].timestamp < best[1][0].timestamp):
                    best = (key, queue)
            if best is None or best[1][0].timestamp > limit:
                return
            yield best[0], best[1].popleft()
