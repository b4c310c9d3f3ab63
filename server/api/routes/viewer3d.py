"""``/api/v1/viewer3d``: the Viser 3D view of the orthosis, behind the login.

* ``GET /viewer3d/`` and ``GET /viewer3d/{path}``: Viser's client page and its assets (any logged-in role;
  401 without a login, 403 for a foreign ``Origin``). Not in the OpenAPI document (HTML and assets).
* WebSocket ``/viewer3d`` (where Viser's client connects: the page URL without its trailing slash):
  refused before ``accept`` with 1008 for a foreign ``Origin`` or a missing/invalid login token, then
  relayed to the loopback Viser server (``server.viewer3d.proxy``).
* ``POST /viewer3d/follow`` {session_id}: which session's device the scene follows (any logged-in role).
* ``POST /viewer3d/replay`` {session_id}: the scene replays a finished session's recording at its recorded
  pace (any logged-in role; 404 without a recording, 409 while the session runs or is still recorded).

The scene (one per process, ``app.state.viewer3d``) starts on the first page or WebSocket request.
"""

from __future__ import annotations

import logging
from typing import Annotated

from fastapi import APIRouter, Request, WebSocket
from fastapi.params import Path
from fastapi.responses import RedirectResponse, Response
from pydantic import BaseModel, Field
from starlette.concurrency import run_in_threadpool

from server.api.deps import CurrentUser, SessionDep
from server.db.models import SessionState, TherapySession
from server.errors import ConflictError, NotFoundError, PermissionDeniedError
from server.live.access import login_token, origin_allowed
from server.recording.service import RecordingService
from server.schemas.common import MAX_ID
from server.viewer3d.access import logged_in_user
from server.viewer3d.proxy import client_file, relay
from server.viewer3d.recorded import recorded_motion
from server.viewer3d.scene import Viewer3D

logger = logging.getLogger(__name__)

router = APIRouter(prefix="/viewer3d", tags=["viewer3d"])
root_router = APIRouter(include_in_schema=False)
"""Files Viser's page asks for by absolute path (outside ``/api/v1``); public, like any site's logo."""


@root_router.get("/logo.svg")
def viser_logo() -> Response:
    """Viser's client always fetches ``/logo.svg`` from the site root, even with the logo hidden."""
    found = client_file("logo.svg")
    if found is None:
        raise NotFoundError("file", "logo.svg")
    content, media_type = found
    return Response(content, media_type=media_type, headers={"Cache-Control": "public, max-age=86400"})


CLOSE_POLICY = 1008


class FollowRequest(BaseModel):
    """Which session the 3D view follows."""

    session_id: int = Field(ge=1, le=MAX_ID)


class FollowPublic(BaseModel):
    """What the 3D view follows now."""

    session_id: int
    device_id: int


class ReplayRequest(BaseModel):
    """Which session's recording the 3D view replays."""

    session_id: int = Field(ge=1, le=MAX_ID)


class ReplayPublic(BaseModel):
    """The replay the 3D view started."""

    session_id: int
    frames: int = Field(description="Samples shown, from the recording's 50 Hz review channels.")
    duration_s: float = Field(description="How long the replay runs at the recorded pace, s.")


def _check_origin(request: Request) -> None:
    if not origin_allowed(request, request.app.state.settings.allowed_origins):
        raise PermissionDeniedError("origin not allowed")


@router.post("/follow", response_model=FollowPublic)
def follow_session(body: FollowRequest, request: Request, _user: CurrentUser, db: SessionDep) -> FollowPublic:
    """Makes the 3D view follow a session's device (any logged-in role)."""
    _check_origin(request)
    session = db.get(TherapySession, body.session_id)
    if session is None:
        raise NotFoundError("session", body.session_id)
    viewer: Viewer3D = request.app.state.viewer3d
    viewer.follow(session.id, session.device_id)
    return FollowPublic(session_id=session.id, device_id=session.device_id)


@router.post("/replay", response_model=ReplayPublic)
def replay_session(body: ReplayRequest, request: Request, _user: CurrentUser, db: SessionDep) -> ReplayPublic:
    """Replays a session's recording in the 3D view at its recorded pace (any logged-in role).

    404: unknown session or no recording; 409: the session is RUNNING (or PAUSED: still recorded), or its
    recording holds no samples. A recording cut short by a crash is recovered first.
    """
    _check_origin(request)
    session = db.get(TherapySession, body.session_id)
    if session is None:
        raise NotFoundError("session", body.session_id)
    if session.state is SessionState.RUNNING:
        raise ConflictError(f"session {session.id} is RUNNING: stop it to replay its recording")
    recordings: RecordingService = request.app.state.recordings
    stream, _size = recordings.open_export(session.id)
    with stream:
        motion = recorded_motion(stream)
    viewer: Viewer3D = request.app.state.viewer3d
    replay = viewer.replay(session.id, motion)
    return ReplayPublic(session_id=session.id, frames=replay.frames, duration_s=round(replay.duration_s, 3))


@router.get("", include_in_schema=False)
def client_root(request: Request, _user: CurrentUser) -> RedirectResponse:
    """The page needs its trailing slash (its assets and WebSocket URL are relative to it)."""
    return RedirectResponse(str(request.url.replace(path=request.url.path + "/")))


@router.get("/{path:path}", include_in_schema=False)
async def client_asset(request: Request, path: Annotated[str, Path()], _user: CurrentUser) -> Response:
    """Viser's client page (``/viewer3d/``) and its assets; the first page request starts the scene."""
    _check_origin(request)
    found = client_file(path)
    if found is None:
        raise NotFoundError("viewer3d file", path)
    if path in ("", "index.html"):
        viewer: Viewer3D = request.app.state.viewer3d
        await run_in_threadpool(viewer.scene)
    content, media_type = found
    return Response(content, media_type=media_type, headers={"Cache-Control": "private, max-age=300"})


@router.websocket("")
async def viewer_socket(websocket: WebSocket) -> None:
    """Relays the browser's Viser WebSocket after the Origin and login checks."""
    state = websocket.app.state
    if not origin_allowed(websocket, state.settings.allowed_origins):
        logger.warning("3D viewer socket refused: foreign origin %s", websocket.headers.get("origin"))
        await websocket.close(code=CLOSE_POLICY, reason="origin not allowed")
        return
    user = await run_in_threadpool(logged_in_user, state.session_factory, state.clock, login_token(websocket))
    if isinstance(user, str):
        await websocket.close(code=CLOSE_POLICY, reason=user[:120])
        return
    viewer: Viewer3D = state.viewer3d
    scene = await run_in_threadpool(viewer.scene)
    await relay(websocket, scene.port)
