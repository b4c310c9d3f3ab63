"""Sessions: the transition table, one controller, one active session per device, STOP from anyone."""

from __future__ import annotations

import pytest
from fastapi import FastAPI
from sqlalchemy import select
from sqlalchemy.orm import Session

from server.db.models import AuditEntry, CommandKind, DeviceCommand, SessionState
from server.services import sessions
from server.services.sessions import TRANSITIONS, SessionAction
from tests.server.server_helpers import (
    API,
    DeviceHandle,
    FakeClock,
    Headers,
    TestClient,
    new_session,
    register_device,
)

HTTP_ACTIONS = (SessionAction.START, SessionAction.PAUSE, SessionAction.RESUME)
PATHS_TO_STATE: dict[SessionState, tuple[SessionAction, ...]] = {
    SessionState.CREATED: (),
    SessionState.RUNNING: (SessionAction.START,),
    SessionState.PAUSED: (SessionAction.START, SessionAction.PAUSE),
    SessionState.STOPPED: (SessionAction.STOP,),
    SessionState.RECOVERED: (SessionAction.START, SessionAction.RECOVER),
}
CASES = [(state, action) for state in SessionState for action in HTTP_ACTIONS]


def _bring_to(
    app: FastAPI, client: TestClient, headers: Headers, session_id: int, state: SessionState
) -> None:
    for action in PATHS_TO_STATE[state]:
        if action == SessionAction.RECOVER:
            with app.state.session_factory() as db:
                sessions.recover(db, app.state.clock, sessions.get_session(db, session_id))
        else:
            assert (
                client.post(f"{API}/sessions/{session_id}/{action.value}", headers=headers).status_code == 200
            )
    assert client.get(f"{API}/sessions/{session_id}", headers=headers).json()["state"] == state.value


@pytest.mark.parametrize(("state", "action"), CASES, ids=[f"{s.value}-{a.value}" for s, a in CASES])
def test_every_transition_follows_the_table_and_illegal_ones_are_409(
    app: FastAPI,
    client: TestClient,
    therapist_headers: Headers,
    session_id: int,
    state: SessionState,
    action: SessionAction,
) -> None:
    _bring_to(app, client, therapist_headers, session_id, state)
    response = client.post(f"{API}/sessions/{session_id}/{action.value}", headers=therapist_headers)
    expected = TRANSITIONS.get((state, action))
    if expected is None:
        assert response.status_code == 409, response.text
        assert f"is {state.value}: cannot {action.value}" in response.json()["detail"]
    else:
        assert response.status_code == 200, response.text
        assert response.json()["state"] == expected.value


def test_stopped_is_terminal_and_every_other_state_can_stop() -> None:
    assert not [key for key in TRANSITIONS if key[0] == SessionState.STOPPED]
    for state in set(SessionState) - {SessionState.STOPPED}:
        assert TRANSITIONS[(state, SessionAction.STOP)] == SessionState.STOPPED


@pytest.mark.parametrize("state", list(SessionState), ids=[s.value for s in SessionState])
def test_a_viewer_can_always_stop_and_stopping_is_idempotent(
    app: FastAPI,
    client: TestClient,
    therapist_headers: Headers,
    viewer_headers: Headers,
    session_id: int,
    db: Session,
    state: SessionState,
) -> None:
    _bring_to(app, client, therapist_headers, session_id, state)
    for _ in range(2):
        response = client.post(f"{API}/sessions/{session_id}/stop", headers=viewer_headers)
        assert response.status_code == 200, response.text
        assert response.json()["state"] == "STOPPED"
        assert response.json()["allowed_actions"] == []
    stops = db.scalars(select(AuditEntry).where(AuditEntry.action == "session.stop")).all()
    assert [entry.actor for entry in stops][-2:] == ["viewer", "viewer"]
    assert stops[-1].outcome == "already_stopped"
    commands = db.scalars(select(DeviceCommand).where(DeviceCommand.kind == CommandKind.STOP)).all()
    was_active = state in sessions.ACTIVE_STATES
    assert len(commands) == (1 if was_active else 0)
    assert all(command.priority == 0 for command in commands)


def test_stop_needs_a_login(client: TestClient, session_id: int) -> None:
    assert client.post(f"{API}/sessions/{session_id}/stop").status_code == 401


def test_stop_goes_to_the_device_before_everything_else(
    client: TestClient, therapist_headers: Headers, device: DeviceHandle, running_session_id: int
) -> None:
    client.post(f"{API}/sessions/{running_session_id}/pause", headers=therapist_headers)
    client.post(f"{API}/sessions/{running_session_id}/stop", headers=therapist_headers)
    pending = client.get(f"{API}/devices/commands", headers=device.headers).json()["data"]
    assert [command["kind"] for command in pending] == ["stop", "start", "pause"]
    start = pending[1]
    assert start["payload"]["gait_period_s"] == pytest.approx(1.2 / (2.0 / 3.6))
    assert start["payload"]["assistance_left"] == pytest.approx(0.5)
    ack = client.post(f"{API}/devices/commands/{pending[0]['id']}/ack", headers=device.headers)
    assert ack.json()["state"] == "ACKED"
    left = client.get(f"{API}/devices/commands", headers=device.headers).json()["data"]
    assert [command["kind"] for command in left] == ["start", "pause"]


def test_the_starter_controls_and_others_must_take_control(
    client: TestClient,
    therapist_headers: Headers,
    therapist2_headers: Headers,
    viewer_headers: Headers,
    running_session_id: int,
    db: Session,
) -> None:
    url = f"{API}/sessions/{running_session_id}"
    controller = client.get(url, headers=viewer_headers).json()["controller_id"]
    me = client.get(f"{API}/users/me", headers=therapist_headers).json()["id"]
    assert controller == me
    refused = client.post(f"{url}/pause", headers=therapist2_headers)
    assert refused.status_code == 409
    assert "take control first" in refused.json()["detail"]
    assert client.post(f"{url}/take-control", headers=viewer_headers).status_code == 403
    taken = client.post(f"{url}/take-control", headers=therapist2_headers)
    assert taken.status_code == 200
    assert taken.json()["controller_id"] != me
    assert client.post(f"{url}/pause", headers=therapist_headers).status_code == 409
    assert client.post(f"{url}/pause", headers=therapist2_headers).status_code == 200
    handover = db.scalars(select(AuditEntry).where(AuditEntry.action == "session.take_control")).one()
    assert handover.old == {"controller_id": me}
    assert handover.actor == "therapist2"


def test_control_cannot_be_taken_of_a_session_not_yet_started(
    client: TestClient, therapist2_headers: Headers, session_id: int
) -> None:
    assert (
        client.post(f"{API}/sessions/{session_id}/take-control", headers=therapist2_headers).status_code
        == 409
    )


def test_a_device_runs_one_session_at_a_time(
    client: TestClient,
    admin_headers: Headers,
    therapist_headers: Headers,
    patient_id: int,
    device: DeviceHandle,
    running_session_id: int,
) -> None:
    second = new_session(client, therapist_headers, patient_id, device.id)
    response = client.post(f"{API}/sessions/{second}/start", headers=therapist_headers)
    assert response.status_code == 409
    assert f"already runs session {running_session_id}" in response.json()["detail"]
    other_device = register_device(client, admin_headers, serial="CW2-0002")
    third = new_session(client, therapist_headers, patient_id, other_device.id)
    assert client.post(f"{API}/sessions/{third}/start", headers=therapist_headers).status_code == 200
    client.post(f"{API}/sessions/{running_session_id}/stop", headers=therapist_headers)
    assert client.post(f"{API}/sessions/{second}/start", headers=therapist_headers).status_code == 200


def test_sessions_need_known_patient_and_device(
    client: TestClient, therapist_headers: Headers, patient_id: int, device: DeviceHandle
) -> None:
    body = {"patient_id": patient_id, "device_id": 99}
    assert client.post(f"{API}/sessions", json=body, headers=therapist_headers).status_code == 404
    body = {"patient_id": 99, "device_id": device.id}
    assert client.post(f"{API}/sessions", json=body, headers=therapist_headers).status_code == 404
    assert client.get(f"{API}/sessions/99", headers=therapist_headers).status_code == 404


def test_a_new_session_starts_at_the_prescription_safest_corner(
    client: TestClient, therapist_headers: Headers, patient_id: int, device: DeviceHandle
) -> None:
    created = new_session(client, therapist_headers, patient_id, device.id)
    requested = client.get(f"{API}/sessions/{created}", headers=therapist_headers).json()["requested"]
    assert requested["assistance_left_pct"] == 90.0
    assert requested["assistance_right_pct"] == 60.0
    assert requested["gait_speed_km_h"] == 1.5


def test_a_revoked_device_gets_no_new_sessions(
    client: TestClient,
    admin_headers: Headers,
    therapist_headers: Headers,
    patient_id: int,
    device: DeviceHandle,
) -> None:
    assert client.post(f"{API}/devices/{device.id}/revoke", headers=admin_headers).status_code == 200
    body = {"patient_id": patient_id, "device_id": device.id}
    assert client.post(f"{API}/sessions", json=body, headers=therapist_headers).status_code == 409
    assert client.get(f"{API}/devices/commands", headers=device.headers).status_code == 401


def test_session_times_are_utc(
    client: TestClient, clock: FakeClock, therapist_headers: Headers, running_session_id: int
) -> None:
    body = client.get(f"{API}/sessions/{running_session_id}", headers=therapist_headers).json()
    assert body["started_at"] in ("2026-03-01T09:00:00Z", "2026-03-01T09:00:00+00:00")
