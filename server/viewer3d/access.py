"""Login check for the 3D viewer's WebSocket, before ``accept`` (Origin: ``server.live.access``)."""

from __future__ import annotations

from sqlalchemy.orm import Session, sessionmaker

from server.core.clock import Clock
from server.errors import NotAuthenticatedError
from server.services import accounts


def logged_in_user(factory: sessionmaker[Session], clock: Clock, token: str | None) -> int | str:
    """Checks the login token (blocking: run it on a worker thread).

    Returns:
        The user's id, or the reason for refusing.
    """
    if not token:
        return "not authenticated: log in first"
    with factory() as db:
        try:
            return accounts.authenticate(db, clock, token).id
        except NotAuthenticatedError as error:
            return str(error)
