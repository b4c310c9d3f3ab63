"""Drive the bridge's decoding from a recorded CAN log, with no device: as fast as possible or at pace.

The frames go out in timestamp order across the buses, each bus's own order kept (``TimestampMerge`` with a
``REPLAY_REORDER_WINDOW_S`` window): files written by recorders that drained one bus and then the other
have timestamps going back by up to a drain batch between the buses.
"""

from __future__ import annotations

import logging
import pathlib
import time
from collections.abc import Callable, Iterator

import can

from device_bridge.errors import RecordingError
from device_bridge.frame_order import TimestampMerge
from device_bridge.recorder import BUS_OF_CHANNEL, CHANNEL_OF_BUS, bus_of_channel, check_record_path

logger = logging.getLogger(__name__)

REPLAY_REORDER_WINDOW_S = 1.0
"""Frames of the two buses up to this far out of order in the file are put back in order, in s (the old
recorder's 4,096-frame drain batch is about 0.6 s of one bus)."""
FrameSink = Callable[[str, can.Message, float], None]
"""``sink(bus_name, msg, now_s)``, e.g. ``Bridge.feed``."""


def recorded_frames(path: str | pathlib.Path) -> Iterator[tuple[str, can.Message]]:
    """``(bus_name, frame)`` of a recorded file in timestamp order across the buses (each bus's order kept);
    frames of other channels are skipped and counted."""
    p = check_record_path(path)
    if not p.is_file():
        raise RecordingError(f"cannot replay {p}: no such file")
    skipped = 0
    try:
        reader = can.LogReader(p)
    except ValueError as exc:
        raise RecordingError(f"cannot replay {p}: {exc}") from exc
    merge = TimestampMerge(tuple(BUS_OF_CHANNEL), REPLAY_REORDER_WINDOW_S)
    with reader:
        for msg in reader:
            bus = bus_of_channel(msg.channel)
            if bus is None:
                skipped += 1
                continue
            merge.push(CHANNEL_OF_BUS[bus], msg)
            # Only the window: the other bus may be silent for good (a lost bus), not just behind.
            for key, ready in merge.pop_ready(merge.newest_s - REPLAY_REORDER_WINDOW_S):
                yield BUS_OF_CHANNEL[key], ready
        for key, ready in merge.pop_ready(float("inf")):
            yield BUS_OF_CHANNEL[key], ready
    if skipped:
        logger.warning("replay of %s skipped %s frames of channels other than the two legs", p.name, skipped)


def replay(
    path: str | pathlib.Path,
    sink: FrameSink,
    pace: bool = False,
    sleep: Callable[[float], None] = time.sleep,
    clock: Callable[[], float] = time.monotonic,
    should_stop: Callable[[], bool] = lambda: False,
) -> int:
    """Feed every recorded frame to ``sink`` with its recorded timestamp as the bridge clock.

    Args:
        path: a recorded file (``RECORD_SUFFIXES``).
        sink: receives ``(bus_name, msg, now_s)``; ``now_s`` is the recorded timestamp in s.
        pace: wait between frames so they arrive at the recorded rate (else as fast as possible).
        sleep, clock: time functions for pacing (injectable for tests).
        should_stop: polled between frames; True ends the replay early.

    Returns:
        Frames fed.
    """
    fed = 0
    start_wall: float | None = None
    start_rec = 0.0
    for bus, msg in recorded_frames(path):
        if should_stop():
            break
        if pace:
            if start_wall is None:
                start_wall, start_rec = clock(), msg.timestamp
            ahead = (msg.timestamp - start_rec) - (clock() - start_wall)
            if ahead > 0.002:  # sleep in steps of ≥ 2 ms, not per frame
                sleep(ahead)
        sink(bus, msg, msg.timestamp)
        fed += 1
    return fed
