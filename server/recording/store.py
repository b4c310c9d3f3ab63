"""Where recordings live: ``RecordingStore`` (the interface) and ``LocalRecordingStore`` (a folder).

An object store can replace the folder (DESIGN §8): it needs the same few operations. Live writing
wants a local file either way (a store would upload a finished file and keep crash recovery local).
"""

from __future__ import annotations

from collections.abc import Sequence
from datetime import datetime
from pathlib import Path
from typing import BinaryIO, Protocol

from server.recording.records import SettingChangeRecord
from server.recording.recovery import has_footer, recover_recording

RECORDINGS_DIRNAME = "recordings"


class RecordingStore(Protocol):
    """Recording files by session id."""

    def open_for_write(self, session_id: int) -> BinaryIO:
        """A new, empty recording of the session (replacing none: it must not exist)."""

    def open_for_read(self, session_id: int) -> BinaryIO:
        """The session's recording, for reading from the start."""

    def exists(self, session_id: int) -> bool:
        """Whether the session has a recording."""

    def is_complete(self, session_id: int) -> bool:
        """Whether the session's recording ends with an MCAP footer (finished or recovered)."""

    def size_bytes(self, session_id: int) -> int:
        """The recording's size in bytes."""

    def recover(
        self,
        session_id: int,
        *,
        setting_changes: Sequence[SettingChangeRecord] = (),
        recovered_at: datetime | None = None,
    ) -> None:
        """Rewrites a truncated recording into a complete one, keeping every readable message, adding the
        setting changes it lacks and the ``recording`` and ``recovered`` metadata."""

    def session_ids(self) -> list[int]:
        """Sessions with a recording, ascending."""


class LocalRecordingStore:
    """Recordings as ``<root>/session-<id>.mcap``.

    Args:
        root: the folder (created when the first recording starts), by default ``<data_dir>/recordings``.
    """

    def __init__(self, root: Path) -> None:
        self.root = root

    def path_of(self, session_id: int) -> Path:
        """The file of a session's recording."""
        return self.root / f"session-{session_id}.mcap"

    def open_for_write(self, session_id: int) -> BinaryIO:
        """A new file (``FileExistsError`` if the session already has one)."""
        self.root.mkdir(parents=True, exist_ok=True)
        return self.path_of(session_id).open("xb")

    def open_for_read(self, session_id: int) -> BinaryIO:
        """The file, opened for reading."""
        return self.path_of(session_id).open("rb")

    def exists(self, session_id: int) -> bool:
        """Whether the file exists."""
        return self.path_of(session_id).is_file()

    def is_complete(self, session_id: int) -> bool:
        """Whether the file ends with the MCAP footer magic."""
        return has_footer(self.path_of(session_id))

    def size_bytes(self, session_id: int) -> int:
        """The file's size in bytes."""
        return self.path_of(session_id).stat().st_size

    def recover(
        self,
        session_id: int,
        *,
        setting_changes: Sequence[SettingChangeRecord] = (),
        recovered_at: datetime | None = None,
    ) -> None:
        """Rewrites a truncated file in place (``recover_recording``)."""
        recover_recording(
            self.path_of(session_id), setting_changes=setting_changes, recovered_at=recovered_at
        )

    def session_ids(self) -> list[int]:
        """Ids of the files present."""
        ids = []
        for path in self.root.glob("session-*.mcap"):
            suffix = path.stem.removeprefix("session-")
            if suffix.isdigit():
                ids.append(int(suffix))
        return sorted(ids)
