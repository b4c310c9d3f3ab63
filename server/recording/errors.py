"""The recording package's errors (under the server's one root, ``server.errors.ServerError``)."""

from __future__ import annotations

from server.errors import ServerError


class RecordingError(ServerError):
    """Base of the recording package's errors."""


class ColumnLayoutError(RecordingError):
    """A sample block's columns differ from the layout the recording started with."""


class UnreadableRecordingError(RecordingError):
    """A recording file holds no readable MCAP header (nothing can be recovered)."""
