"""A session's gait-cycle report (paper Figs. 9-10), from the strides gathered while it ran."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path
from fastapi.responses import JSONResponse

from server.api.deps import CurrentUser, SessionDep
from server.api.routes.recordings import RecordingsDep
from server.reports.presenter import report_json
from server.schemas.common import MAX_ID
from server.services import sessions

router = APIRouter(prefix="/sessions", tags=["reports"])

SessionId = Annotated[int, Path(ge=1, le=MAX_ID)]


@router.get(
    "/{session_id}/report",
    response_class=JSONResponse,
    responses={200: {"content": {"application/json": {"schema": {"type": "object"}}}}},
)
def read_report(
    session_id: SessionId, db: SessionDep, _user: CurrentUser, recordings: RecordingsDep
) -> JSONResponse:
    """Mean ± sd over strides per joint and pulley, torque-speed covariance, RMS errors and peaks against
    the actuator limits (404 for a session never recorded; 409 before each leg has a complete stride)."""
    session = sessions.get_session(db, session_id)
    return JSONResponse(report_json(recordings.report(session.id)))
