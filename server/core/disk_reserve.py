"""A reserve of disk space the server keeps so that, on a full disk, STOP and its alarms can still be written.

At start-up the server writes ``RESERVE_FILENAME`` (``Settings.disk_reserve_bytes``) into its data folder,
if the space is there. When a write that must not be lost meets a full disk, the reserve is given up
(``release``) and the write tried again: the database and the alarm that says the disk is full get the room.
The reserve is made again (``ensure``) once space returns.
"""

from __future__ import annotations

import errno
import logging
import os
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

logger = logging.getLogger(__name__)

T = TypeVar("T")
RESERVE_FILENAME = ".disk-reserve"
_CHUNK = 1 << 20


def is_disk_full(error: BaseException) -> bool:
    """Whether ``error`` (or what caused it) says the disk or the database is full."""
    seen: BaseException | None = error
    while seen is not None:
        if isinstance(seen, OSError) and seen.errno in (errno.ENOSPC, errno.EDQUOT):
            return True
        if "disk is full" in str(seen) or "database or disk is full" in str(seen):
            return True
        seen = seen.__cause__ or seen.__context__
    return False


class DiskReserve:
    """The reserve file in ``folder`` of ``size_bytes`` (0: none)."""

    def __init__(self, folder: Path, size_bytes: int) -> None:
        self.path = folder / RESERVE_FILENAME
        self.size_bytes = size_bytes

    @property
    def held(self) -> bool:
        """Whether the reserve is on disk at its full size."""
        try:
            return self.path.stat().st_size >= self.size_bytes > 0
        except OSError:
            return False

    def ensure(self) -> bool:
        """Writes the reserve if it is missing and twice its size is free; returns whether it is held."""
        if self.size_bytes <= 0 or self.held:
            return self.held
        try:
            if shutil.disk_usage(self.path.parent).free < 2 * self.size_bytes:
                logger.warning(
                    "no room for the %s-byte disk reserve in %s", self.size_bytes, self.path.parent
                )
                return False
            with self.path.open("wb") as out:
                left = self.size_bytes
                while left > 0:
                    out.write(b"\0" * min(_CHUNK, left))
                    left -= _CHUNK
                out.flush()
                os.fsync(out.fileno())
        except OSError as error:
            logger.warning("could not write the disk reserve %s: %s", self.path, error)
            self.path.unlink(missing_ok=True)
            return False
        return True

    def release(self) -> bool:
        """Gives the reserve's space back to the disk; returns whether there was one to give."""
        try:
            self.path.unlink()
        except FileNotFoundError:
            return False
        logger.critical(
            "disk full: the %s-byte reserve was released for STOP and its alarms", self.size_bytes
        )
        return True


def write_with_reserve(reserve: DiskReserve | None, write: Callable[[], T]) -> T:
    """``write()``; if the disk is full, the reserve is released and ``write()`` tried once more.

    Raises:
        Whatever the last try raised.
    """
    try:
        return write()
    except Exception as error:
        if reserve is None or not is_disk_full(error) or not reserve.release():
            raise
    return write()
