"""A session's gait-cycle report (paper Figs. 9-10), from the strides gathered while it ran."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path
from fastapi.responses import JSONResponse
from sqlalchemy.orm import Session

from server.api.deps import HeavyUser, HeavyWorkDep, SessionDep
from server.api.routes.recordings import RecordingsDep
from server.recording.service import RecordingService
from server.reports.presenter import report_json
from server.schemas.common import HEAVY_RESPONSES, MAX_ID
from server.services import sessions

router = APIRouter(prefix="/sessions", tags=["reports"])

SessionId = Annotated[int, Path(ge=1, le=MAX_ID)]


def _report_response(db: Session, recordings: RecordingService, session_id: int) -> JSONResponse:
    """The report, computed and encoded (blocking: a heavy-work job)."""
    session = sessions.get_session(db, session_id)
    return JSONResponse(report_json(recordings.report(session.id)))


@router.get(
    "/{session_id}/report",
    response_class=JSONResponse,
    responses={200: {"content": {"application/json": {"schema": {"type": "object"}}}}, **HEAVY_RESPONSES},
)
async def read_report(
    session_id: SessionId, db: SessionDep, user: HeavyUser, recordings: RecordingsDep, heavy: HeavyWorkDep
) -> JSONResponse:
    """Mean ± sd over strides per joint and pulley, torque-speed covariance, RMS errors and peaks against
    the actuator limits (404 for a session never recorded; 409 before each leg has a complete stride;
    computed on the heavy-work executor: 429 past the user's rate limit, 503 when its queue is full)."""
    return await heavy.run(_report_response, db, recordings, session_id, user_id=user.id)
