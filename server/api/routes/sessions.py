"""Therapy sessions: lifecycle, control handover, settings and the device's read-back."""

from __future__ import annotations

import logging
from typing import Annotated

from fastapi import APIRouter, Path, Query, Request

from server.api.deps import ClockDep, CommandSinkDep, CurrentUser, DeviceAuth, SessionDep, TherapistUser
from server.api.presenters import change_public, session_public
from server.db.models import AlarmSeverity, SessionState, TherapySession
from server.db.repositories import SettingChangeRepository, TherapySessionRepository
from server.errors import ServerError
from server.recording.service import session_info
from server.schemas.common import MAX_ID
from server.schemas.sessions import (
    SessionCreate,
    SessionPublic,
    SessionsPublic,
    SettingChangePublic,
    SettingChangesPublic,
    SettingsAppliedReport,
    SettingsUpdate,
)
from server.services import alarms, sessions, setting_changes
from server.services.patients import get_patient
from server.services.sessions import SessionAction
from server.services.setting_changes import SettingTargets

logger = logging.getLogger(__name__)

router = APIRouter(prefix="/sessions", tags=["sessions"])

RECORDER_ALARM_CODE = 0xFF10
"""Server alarm: the session's recording could not start (the session runs; nothing is recorded)."""

SessionId = Annotated[int, Path(ge=1, le=MAX_ID)]
FilterId = Annotated[int | None, Query(ge=1, le=MAX_ID)]


@router.get("")
def list_sessions(
    db: SessionDep,
    _user: CurrentUser,
    patient_id: FilterId = None,
    device_id: FilterId = None,
    state: SessionState | None = None,
    offset: Annotated[int, Query(ge=0, le=MAX_ID)] = 0,
    limit: Annotated[int, Query(ge=1, le=500)] = 100,
) -> SessionsPublic:
    """Sessions, newest first, filtered by patient, device or state."""
    conditions = []
    if patient_id is not None:
        conditions.append(TherapySession.patient_id == patient_id)
    if device_id is not None:
        conditions.append(TherapySession.device_id == device_id)
    if state is not None:
        conditions.append(TherapySession.state == state)
    rows, count = TherapySessionRepository(db).page(
        *conditions, offset=offset, limit=limit, newest_first=True
    )
    return SessionsPublic(data=[session_public(db, row) for row in rows], count=count)


@router.post("", status_code=201)
def create_session(
    body: SessionCreate, db: SessionDep, clock: ClockDep, user: TherapistUser
) -> SessionPublic:
    """Creates a session; absent settings start at the prescription's safest corner."""
    initial = None
    if (
        body.assistance_left_pct is not None
        or body.assistance_right_pct is not None
        or body.gait_speed_km_h is not None
    ):
        patient = get_patient(db, body.patient_id)
        initial = SettingTargets(
            body.assistance_left_pct
            if body.assistance_left_pct is not None
            else patient.assistance_left_max * 100,
            body.assistance_right_pct
            if body.assistance_right_pct is not None
            else patient.assistance_right_max * 100,
            body.gait_speed_km_h if body.gait_speed_km_h is not None else patient.gait_speed_min_km_h,
        )
    session = sessions.create_session(db, clock, user, body.patient_id, body.device_id, initial)
    return session_public(db, session)


@router.get("/{session_id}")
def read_session(session_id: SessionId, db: SessionDep, _user: CurrentUser) -> SessionPublic:
    """One session (any role: watching is read-only)."""
    return session_public(db, sessions.get_session(db, session_id))


def _transition(
    db: SessionDep,
    clock: ClockDep,
    sink: CommandSinkDep,
    user: TherapistUser,
    session_id: int,
    action: SessionAction,
) -> SessionPublic:
    session = sessions.transition(db, clock, sink, user, sessions.get_session(db, session_id), action)
    return session_public(db, session)


@router.post("/{session_id}/start")
def start_session(
    request: Request,
    session_id: SessionId,
    db: SessionDep,
    clock: ClockDep,
    sink: CommandSinkDep,
    user: TherapistUser,
) -> SessionPublic:
    """CREATED → RUNNING; the caller becomes the controlling therapist and the recording starts."""
    session = sessions.transition(
        db, clock, sink, user, sessions.get_session(db, session_id), SessionAction.START
    )
    try:
        request.app.state.recordings.start(session_info(db, session))
    except (ServerError, OSError) as exc:
        # The therapy goes on (the device is supervised without us); the missing recording is an alarm.
        logger.error("session %s: the recording did not start: %s", session.id, exc)
        _raise_not_recorded(db, clock, session.device_id, session.id, str(exc))
    return session_public(db, session)


def _raise_not_recorded(db: SessionDep, clock: ClockDep, device_id: int, session_id: int, why: str) -> None:
    """The server alarm that a session goes on without a recording (so nobody believes it is in the file)."""
    alarms.raise_server_alarm(
        db,
        clock,
        code=RECORDER_ALARM_CODE,
        text=f"This session is not being recorded: {why}",
        severity=AlarmSeverity.WARNING,
        device_id=device_id,
        session_id=session_id,
    )


@router.post("/{session_id}/pause")
def pause_session(
    session_id: SessionId, db: SessionDep, clock: ClockDep, sink: CommandSinkDep, user: TherapistUser
) -> SessionPublic:
    """RUNNING/RECOVERED → PAUSED (controller only)."""
    return _transition(db, clock, sink, user, session_id, SessionAction.PAUSE)


@router.post("/{session_id}/resume")
def resume_session(
    request: Request,
    session_id: SessionId,
    db: SessionDep,
    clock: ClockDep,
    sink: CommandSinkDep,
    user: TherapistUser,
) -> SessionPublic:
    """PAUSED → RUNNING (controller only).

    A session whose recording is closed (recovered after a server restart: one file per session) or never
    started may go on, but unrecorded, and that is raised as an alarm.
    """
    resumed = _transition(db, clock, sink, user, session_id, SessionAction.RESUME)
    if not request.app.state.recordings.is_recording(session_id):
        why = (
            "its recording was closed (by a server restart) or never started. "
            "Stop it and start a new session to record the rest."
        )
        _raise_not_recorded(db, clock, resumed.device_id, session_id, why)
    return resumed


@router.post("/{session_id}/stop")
def stop_session(
    request: Request,
    session_id: SessionId,
    db: SessionDep,
    clock: ClockDep,
    sink: CommandSinkDep,
    user: CurrentUser,
) -> SessionPublic:
    """STOP: any logged-in role, from any state; stopping a stopped session returns it unchanged.

    The recording is finished after the state change is committed (idempotent as well).
    """
    session = sessions.stop(db, clock, sink, user, sessions.get_session(db, session_id))
    try:
        request.app.state.recordings.stop(session.id)
    except (ServerError, OSError):
        logger.exception("session %s: finishing the recording failed", session.id)
    return session_public(db, session)


@router.post("/{session_id}/take-control")
def take_control(
    session_id: SessionId, db: SessionDep, clock: ClockDep, user: TherapistUser
) -> SessionPublic:
    """Makes the caller the controlling therapist of an active session (audited)."""
    session = sessions.take_control(db, clock, user, sessions.get_session(db, session_id))
    return session_public(db, session)


@router.put("/{session_id}/settings", status_code=202)
def change_settings(
    session_id: SessionId,
    body: SettingsUpdate,
    db: SessionDep,
    clock: ClockDep,
    sink: CommandSinkDep,
    user: TherapistUser,
) -> SettingChangePublic:
    """Requests new settings (controller only); checked against hard bounds, prescription, then step size.

    The change stays PENDING until the device reports it applied.
    """
    session = sessions.get_session(db, session_id)
    patient = get_patient(db, session.patient_id)
    requested = SettingTargets(body.assistance_left_pct, body.assistance_right_pct, body.gait_speed_km_h)
    change = setting_changes.request_settings(db, clock, sink, user, session, patient, requested)
    return change_public(db, change, patient.stride_length_m)


@router.get("/{session_id}/settings/changes")
def list_setting_changes(session_id: SessionId, db: SessionDep, _user: CurrentUser) -> SettingChangesPublic:
    """The session's setting changes, oldest first (the first one is the initial settings)."""
    session = sessions.get_session(db, session_id)
    stride_m = get_patient(db, session.patient_id).stride_length_m
    rows = SettingChangeRepository(db).for_session(session.id)
    return SettingChangesPublic(data=[change_public(db, row, stride_m) for row in rows], count=len(rows))


@router.post("/{session_id}/settings/applied", tags=["device link"])
def report_settings_applied(
    session_id: SessionId, body: SettingsAppliedReport, db: SessionDep, clock: ClockDep, device: DeviceAuth
) -> SettingChangePublic:
    """The device's read-back of a change (device token): marks it APPLIED with the applied values."""
    session = sessions.get_session(db, session_id)
    change = setting_changes.report_applied(db, clock, device, session, body)
    return change_public(db, change)
