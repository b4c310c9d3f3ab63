"""Record the raw CAN traffic of both buses to a python-can log file, from separate bus handles.

Formats: ``.blf`` (Vector binary logging), ``.log``/``.log.gz`` (candump -L text, python-can's
``CanutilsLogWriter``, gzip by ``can.Logger``), ``.asc``/``.asc.gz``. Each frame keeps its bus as the
DSP's channel number (0 right, 1 left; written as ``can0``/``can1`` in ``.log``). ``.blf.gz`` is refused:
python-can cannot compress BLF (BLF compresses itself).
"""

from __future__ import annotations

import logging
import pathlib
from collections.abc import Mapping
from typing import Any

import can

from cowalk.can_layout import BUSES
from device_bridge.errors import RecordingError

logger = logging.getLogger(__name__)

RECORD_SUFFIXES = (".blf", ".log", ".log.gz", ".asc", ".asc.gz")
"""File endings the recorder writes and ``replay`` reads."""
CHANNEL_OF_BUS = {bus.name: bus.channel for bus in BUSES}
BUS_OF_CHANNEL = {bus.channel: bus.name for bus in BUSES}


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
        self.frames_written = 0
        self.recv_errors = 0
        self._closed = False

    def poll(self, max_frames: int = 4096) -> int:
        """Write whatever frames are pending on the recorder's handles; returns how many."""
        written = 0
        for channel, bus in self._channels:
            while written < max_frames:
                try:
                    msg = bus.recv(timeout=0.0)
                except (can.CanError, OSError) as exc:
                    self.recv_errors += 1
                    if self.recv_errors == 1 or self.recv_errors % 1000 == 0:
                        logger.warning("recording: receive failed (%s failures): %s", self.recv_errors, exc)
                    break
                if msg is None:
                    break
                self.write(msg, channel)
                written += 1
        return written

    def write(self, msg: can.Message, channel: int) -> None:
        """Write one frame under the given channel number."""
        msg.channel = channel
        self._writer.on_message_received(msg)
        self.frames_written += 1

    def close(self) -> None:
        """Write what is still pending, then finish the file (BLF and gzip need it)."""
        if self._closed:
            return
        self.poll(max_frames=1 << 30)
        self._writer.stop()
        self._closed = True
        logger.info("recorded %s frames to %s", self.frames_written, self.path)
