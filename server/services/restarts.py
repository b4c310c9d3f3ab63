"""What a server restart did to the sessions that were live: said on the dashboard as alarms, never silent.

A crash (SIGKILL, power loss) leaves recordings without a footer: they are recovered up to their last
complete chunk and their sessions marked RECOVERED; a graceful restart finished its files. Either way the
session's recording is closed (one file per session), and the device may still walk: every session live
across the restart gets an alarm that says what happened and what to do, a crash a critical one.
"""

from __future__ import annotations

import logging
from collections.abc import Collection

from sqlalchemy import select
from sqlalchemy.orm import Session

from server.core.clock import Clock
from server.db.models import AlarmSeverity, SessionState, TherapySession
from server.services import alarms

logger = logging.getLogger(__name__)

SERVER_RESTART_ALARM_CODE = 0xFF12
"""Server alarm: the server restarted while this session was live (critical after a crash)."""
RECORDING_RECOVERY_ALARM_CODE = 0xFF13
"""Server alarm: a cut recording could not be recovered at start-up (e.g. the disk is full)."""
LIVE_STATES = (SessionState.RUNNING, SessionState.PAUSED, SessionState.HALTED, SessionState.RECOVERED)


def alarm_live_sessions(
    db: Session, clock: Clock, *, crashed: Collection[int], unrecoverable: Collection[int] = ()
) -> list[int]:
    """Raises the restart alarm of every session live across the restart; returns their ids.

    Args:
        db: database session.
        clock: UTC clock.
        crashed: sessions whose recording was cut (recovered after a crash).
        unrecoverable: sessions whose cut recording could not be recovered.
    """
    live = db.scalars(select(TherapySession).where(TherapySession.state.in_(LIVE_STATES))).all()
    for session in live:
        if session.id in unrecoverable:
            text = (
                "The server stopped unexpectedly during this session and its recording could not be "
                "recovered at start-up (see the next alarm). The session is not recorded from now on: "
                "stop it and start a new session to record the rest."
            )
            severity = AlarmSeverity.CRITICAL
        elif session.id in crashed:
            text = (
                "The server stopped unexpectedly (crash or power loss) during this session. The recording "
                "is kept up to about a second before that; the session is not recorded from now on: stop "
                "it and start a new session to record the rest. The device kept its settings meanwhile."
            )
            severity = AlarmSeverity.CRITICAL
        else:
            text = (
                "The server was restarted during this session. The recording up to the restart is kept; "
                "the session is not recorded from now on: stop it and start a new session to record the rest."
            )
            severity = AlarmSeverity.WARNING
        alarms.raise_server_alarm(
            db,
            clock,
            code=SERVER_RESTART_ALARM_CODE,
            text=text,
            severity=severity,
            device_id=session.device_id,
            session_id=session.id,
        )
    if live:
        logger.warning("sessions live across the restart (alarms raised): %s", [s.id for s in live])
    return [s.id for s in live]


def alarm_unrecoverable(db: Session, clock: Clock, session_id: int, device_id: int | None, why: str) -> None:
    """The alarm that a cut recording could not be recovered (the server starts all the same)."""
    alarms.raise_server_alarm(
        db,
        clock,
        code=RECORDING_RECOVERY_ALARM_CODE,
        text=(
            f"The recording of session {session_id} could not be recovered at start-up: {why}. "
            "Its file is kept as it was; free disk space and restart the server to try again."
        ),
        severity=AlarmSeverity.CRITICAL,
        device_id=device_id,
        session_id=session_id,
    )
