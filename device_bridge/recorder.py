"""Record the raw CAN traffic of both buses to a python-can log file, from separate bus handles.

Formats: ``.blf`` (Vector binary logging), ``.log``/``.log.gz`` (candump -L text, python-can's
``CanutilsLogWriter``, gzip by ``can.Logger``), ``.asc``/``.asc.gz``. Each frame keeps its bus as the
DSP's channel number (0 right, 1 left; written as ``can0``/``can1`` in ``.log``). ``.blf.gz`` is refused:
python-can cannot compress BLF (BLF compresses itself).

The file is in timestamp order across the buses: each poll drains both handles into a ``TimestampMerge``
and writes only the frames no bus can still precede (``RECORD_HOLD_BACK_S`` at most behind the newest).
Draining the right bus and then the left one and writing as read put timestamps back by up to the batch
(thousands of times in 20 s on a busy machine), and a replay then split cycles into extra samples.
"""

from __future__ import annotations

import logging
import pathlib
from collections.abc import Mapping
from typing import Any

import can

from cowalk.can_layout import BUSES
from device_bridge.errors import RecordingError
from device_bridge.frame_order import TimestampMerge

logger = logging.getLogger(__name__)

RECORD_SUFFIXES = (".blf", ".log", ".log.gz", ".asc", ".asc.gz")
"""File endings the recorder writes and ``replay`` reads."""
CHANNEL_OF_BUS = {bus.name: bus.channel for bus in BUSES}
BUS_OF_CHANNEL = {bus.channel: bus.name for bus in BUSES}
RECORD_HOLD_BACK_S = 0.1
"""A frame is written at the latest once it is this far behind the newest one read, in s, even while the
other bus has delivered nothing as new (a silent bus)."""


def check_record_path(path: str | pathlib.Path) -> pathlib.Path:
    """The path if its ending is one the recorder supports; raises ``RecordingError`` otherwise."""
    p = pathlib.Path(path)
    ending = "".join(p.suffixes[-2:]).lower() if p.suffix.lower() == ".gz" else p.suffix.lower()
    if ending not in RECORD_SUFFIXES:
        raise RecordingError(
            f"cannot record to {p.name!r}: expected a file ending in one of {', '.join(RECORD_SUFFIXES)}"
        )
    return p


def bus_of_channel(channel: Any) -> str | None:
    """The bus name of a recorded channel: 0/1, ``can0``/``can1``, ``right``/``left``, ``NAME-right``."""
    if isinstance(channel, int):
        return BUS_OF_CHANNEL.get(channel)
    if isinstance(channel, str):
        text = channel.strip()
        if text.isdigit():
            return BUS_OF_CHANNEL.get(int(text))
        if text.startswith("can") and text[3:].isdigit():
            return BUS_OF_CHANNEL.get(int(text[3:]))
        for name in CHANNEL_OF_BUS:
            if text == name or text.endswith(f"-{name}"):
                return name
    return None


class Recorder:
    """Writes every frame its own bus handles receive to one log file.

    Args:
        buses: ``{"right": bus, "left": bus}``: handles separate from the bridge's (for ``virtual``,
            other handles on the same channels), so the record holds the bridge's own heartbeats too.
        path: output file; its ending picks the format (``RECORD_SUFFIXES``).
    """

    def __init__(self, buses: Mapping[str, can.BusABC], path: str | pathlib.Path) -> None:
        self.path = check_record_path(path)
        self.buses = dict(buses)
        try:
            self._writer = can.Logger(self.path)
        except (OSError, ValueError) as exc:
            raise RecordingError(f"cannot record to {self.path}: {exc}") from exc
        self._channels = [(CHANNEL_OF_BUS[name], bus) for name, bus in self.buses.items()]
        self._merge = TimestampMerge(tuple(c for c, _ in self._channels), RECORD_HOLD_BACK_S)
        self._last_written_s = -float("inf")
        self.frames_written = 0
        self.late_frames = 0
        """Frames that arrived older than one already written (a bus stalled past the hold-back window);
        written with the last written timestamp so that the file's timestamps never go back."""
        self.recv_errors = 0
        self._closed = False

    def poll(self, max_frames: int = 4096) -> int:
        """Read whatever frames are pending on the recorder's handles (round robin), write those that are
        in order; returns how many were read."""
        read = 0
        pending = list(self._channels)
        while pending and read < max_frames:
            for entry in list(pending):
                channel, bus = entry
                msg = self._recv(bus)
                if msg is None:
                    pending.remove(entry)
                    continue
                msg.channel = channel
                self._merge.push(channel, msg)
                read += 1
        self._write_ready(None)
        return read

    def _recv(self, bus: can.BusABC) -> can.Message | None:
        try:
            return bus.recv(timeout=0.0)
        except (can.CanError, OSError) as exc:
            self.recv_errors += 1
            if self.recv_errors == 1 or self.recv_errors % 1000 == 0:
                logger.warning("recording: receive failed (%s failures): %s", self.recv_errors, exc)
            return None

    def _write_ready(self, until_s: float | None) -> None:
        for channel, msg in self._merge.pop_ready(until_s):
            if msg.timestamp < self._last_written_s:
                self.late_frames += 1
                if self.late_frames == 1 or self.late_frames % 1000 == 0:
                    logger.warning(
                        "recording: %s frame(s) arrived after newer ones were written", self.late_frames
                    )
                msg.timestamp = self._last_written_s
            self.write(msg, channel)

    def write(self, msg: can.Message, channel: int) -> None:
        """Write one frame under the given channel number (as it comes: no reordering)."""
        msg.channel = channel
        self._writer.on_message_received(msg)
        self._last_written_s = max(self._last_written_s, msg.timestamp)
        self.frames_written += 1

    def close(self) -> None:
        """Write what is still pending, in order, then finish the file (BLF and gzip need it)."""
        if self._closed:
            return
        self.poll(max_frames=1 << 30)
        self._write_ready(float("inf"))
        self._writer.stop()
        self._closed = True
        logger.info("recorded %s frames to %s", self.frames_written, self.path)
