"""A session's MCAP recording, for download (any role: therapist, admin, viewer), audited."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated, BinaryIO

from fastapi import APIRouter, Depends, Path, Request
from fastapi.responses import StreamingResponse

from server.api.deps import ClockDep, CurrentUser, SessionDep
from server.recording.service import RecordingService
from server.schemas.common import MAX_ID
from server.services import audit, sessions

router = APIRouter(prefix="/sessions", tags=["recordings"])

SessionId = Annotated[int, Path(ge=1, le=MAX_ID)]
EXPORT_READ_BYTES = 1024 * 1024
"""Bytes read and sent at a time while streaming a recording."""


def get_recordings(request: Request) -> RecordingService:
    """The app's recording service."""
    service: RecordingService = request.app.state.recordings
    return service


RecordingsDep = Annotated[RecordingService, Depends(get_recordings)]


def _chunks(stream: BinaryIO) -> Iterator[bytes]:
    with stream:
        while chunk := stream.read(EXPORT_READ_BYTES):
            yield chunk


@router.get(
    "/{session_id}/export",
    response_class=StreamingResponse,
    responses={200: {"content": {"application/octet-stream": {}}, "description": "The MCAP file."}},
)
def export_session(
    session_id: SessionId, db: SessionDep, clock: ClockDep, user: CurrentUser, recordings: RecordingsDep
) -> StreamingResponse:
    """The session's recording as ``session-<id>.mcap`` (404 without one; 409 while it is still written:
    the summary and footer that make it seekable come when the session stops)."""
    session = sessions.get_session(db, session_id)
    stream, size = recordings.open_export(session.id)
    audit.record(
        db,
        clock,
        action="export",
        target=f"session:{session.id}",
        outcome="ok",
        user=user,
        session_id=session.id,
    )
    db.commit()
    headers = {
        "Content-Disposition": f'attachment; filename="session-{session.id}.mcap"',
        "Content-Length": str(size),
    }
    return StreamingResponse(_chunks(stream), media_type="application/octet-stream", headers=headers)
