"""Who may open a browser WebSocket: the Origin check and the login token, both before ``accept``.

Origin (against cross-site WebSocket hijacking, since the login cookie is sent by the browser): an
``Origin`` header must equal one of ``Settings.allowed_origins`` or be the same origin as the request's
``Host``. No ``Origin`` header at all means a non-browser client (a script), which gains nothing from a
cookie it holds anyway: it is let through to the token check. The token comes from ``Authorization:
Bearer`` (scripts) or the ``cowalk_session`` login cookie (browsers), as for the REST API.
"""

from __future__ import annotations

from sqlalchemy.orm import Session, sessionmaker
from starlette.requests import HTTPConnection

from server.core import origins
from server.core.clock import Clock
from server.core.config import SESSION_COOKIE_NAME
from server.db.models import TherapySession
from server.errors import NotAuthenticatedError
from server.services import accounts


def origin_allowed(connection: HTTPConnection, allowed_origins: list[str]) -> bool:
    """Whether the connection's ``Origin`` (if any) is allowed or same-origin."""
    origin = connection.headers.get("origin")
    if origin is None:
        return True
    return origins.origin_allowed(origin, connection.headers.get("host", ""), allowed_origins)


def login_token(connection: HTTPConnection) -> str | None:
    """The login token from ``Authorization: Bearer`` or the session cookie, if any."""
    authorization = connection.headers.get("authorization", "")
    scheme, _, credentials = authorization.partition(" ")
    if scheme.lower() == "bearer" and credentials.strip():
        return credentials.strip()
    return connection.cookies.get(SESSION_COOKIE_NAME) or None


def viewer_device(
    factory: sessionmaker[Session], clock: Clock, token: str | None, session_id: int
) -> tuple[int, int] | str:
    """Checks the token and finds the session's device (blocking: run it on a worker thread).

    Returns:
        ``(user_id, device_id)``, or the reason for refusing.
    """
    if not token:
        return "not authenticated: log in first"
    with factory() as db:
        try:
            user = accounts.authenticate(db, clock, token)
        except NotAuthenticatedError as error:
            return str(error)
        session = db.get(TherapySession, session_id)
        if session is None:
            return f"session {session_id} not found"
        return user.id, session.device_id
