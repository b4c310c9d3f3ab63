"""Who may open a session's 3D view and what it shows: the login check before ``accept`` (Origin:
``server.live.access``) and the session's device and state from the database."""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass

from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from server.core.clock import Clock
from server.db.models import SessionState, TherapySession
from server.errors import NotAuthenticatedError
from server.services import accounts


@dataclass(frozen=True)
class SceneTarget:
    """The session a 3D scene shows: its device (followed live unless STOPPED) and state."""

    session_id: int
    device_id: int
    state: SessionState

    @classmethod
    def of(cls, session: TherapySession) -> SceneTarget:
        """The target of a session row."""
        return cls(session.id, session.device_id, session.state)


def socket_target(
    factory: sessionmaker[Session], clock: Clock, token: str | None, session_id: int
) -> tuple[int, SceneTarget] | str:
    """Checks the login token and finds the session (blocking: run it on a worker thread).

    Returns:
        ``(user_id, what the session's scene shows)``, or the reason for refusing.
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
        return user.id, SceneTarget.of(session)


def session_states(factory: sessionmaker[Session], session_ids: Collection[int]) -> dict[int, SessionState]:
    """The states of those of the sessions that exist (blocking)."""
    if not session_ids:
        return {}
    with factory() as db:
        rows = db.execute(
            select(TherapySession.id, TherapySession.state).where(TherapySession.id.in_(list(session_ids)))
        )
        return {int(session_id): SessionState(state) for session_id, state in rows}
