"""Settings: hard bound → prescription → step size; PENDING until the device reports it applied."""

from __future__ import annotations

from typing import Any

import pytest
from sqlalchemy import select
from sqlalchemy.orm import Session

from server.db.models import AuditEntry, CommandKind, DeviceCommand
from server.services.setting_changes import MAX_ASSISTANCE_STEP_PCT, MAX_SPEED_STEP_KM_H
from tests.server.server_helpers import API, DeviceHandle, Headers, TestClient, register_device, set_settings

# The patient (see helpers.PATIENT): left 20-90 %, right 0-60 %, 1.5-3.0 km/h, stride 1.2 m
# (device: 1.08-4.8 km/h). The running session starts at 50 % / 50 % / 2.0 km/h.


def _error(response: Any) -> dict[str, Any]:
    assert response.status_code == 422, response.text
    return dict(response.json()["detail"][0])


def test_step_limits_are_20_points_and_half_a_km_h() -> None:
    assert (MAX_ASSISTANCE_STEP_PCT, MAX_SPEED_STEP_KM_H) == (20.0, 0.5)


def test_assistance_above_100_percent_is_refused_by_the_device_bound(
    client: TestClient, therapist_headers: Headers, running_session_id: int
) -> None:
    error = _error(set_settings(client, therapist_headers, running_session_id, 101, 50, 2.0))
    assert error["loc"] == ["body", "assistance_left_pct"]
    assert error["bound"] == {"le": 100.0}


def test_speed_outside_the_device_bound_is_refused_before_the_prescription(
    client: TestClient, therapist_headers: Headers, running_session_id: int
) -> None:
    error = _error(set_settings(client, therapist_headers, running_session_id, 50, 50, 5.0))
    assert error["type"] == "device_bound"
    assert error["loc"] == ["body", "gait_speed_km_h"]
    assert error["bound"] == {"min": 1.08, "max": 4.8}
    assert "gait period 0.9-4 s" in error["msg"]


def test_prescription_is_checked_before_step_size(
    client: TestClient, therapist_headers: Headers, running_session_id: int
) -> None:
    error = _error(set_settings(client, therapist_headers, running_session_id, 50, 95, 2.0))
    assert error["type"] == "prescription"
    assert error["loc"] == ["body", "assistance_right_pct"]
    assert error["bound"] == {"min": 0.0, "max": 60.0}
    assert "P-2026-0001" in error["msg"] and "assistance_right_pct" in error["msg"]
    error = _error(set_settings(client, therapist_headers, running_session_id, 50, 50, 3.5))
    assert (error["type"], error["bound"]) == ("prescription", {"min": 1.5, "max": 3.0})


@pytest.mark.parametrize(
    ("left", "right", "speed", "field", "max_step"),
    [
        (71, 50, 2.0, "assistance_left_pct", 20.0),
        (50, 29, 2.0, "assistance_right_pct", 20.0),
        (50, 50, 2.6, "gait_speed_km_h", 0.5),
    ],
)
def test_steps_larger_than_the_limit_are_refused(
    client: TestClient,
    therapist_headers: Headers,
    running_session_id: int,
    left: float,
    right: float,
    speed: float,
    field: str,
    max_step: float,
) -> None:
    error = _error(set_settings(client, therapist_headers, running_session_id, left, right, speed))
    assert error["type"] == "step_limit"
    assert error["loc"] == ["body", field]
    assert error["bound"]["max_step"] == max_step
    assert "per request" in error["msg"]


def test_an_accepted_change_is_pending_in_the_outbox_until_the_device_reports_it_back(
    client: TestClient,
    therapist_headers: Headers,
    viewer_headers: Headers,
    device: DeviceHandle,
    running_session_id: int,
    db: Session,
) -> None:
    response = set_settings(client, therapist_headers, running_session_id, 70, 40, 2.5)
    assert response.status_code == 202, response.text
    change = response.json()
    assert change["state"] == "PENDING"
    assert change["old"]["assistance_left_pct"] == 50.0
    assert change["requested"]["gait_period_s"] == pytest.approx(1.2 / (2.5 / 3.6), abs=1e-6)
    session = client.get(f"{API}/sessions/{running_session_id}", headers=viewer_headers).json()
    assert session["requested"]["assistance_left_pct"] == 70.0
    assert session["applied"] is None
    command = db.scalars(select(DeviceCommand).where(DeviceCommand.kind == CommandKind.SETTINGS)).one()
    assert command.payload == {
        "change_id": change["id"],
        "assistance_left": 0.7,
        "assistance_right": 0.4,
        "gait_period_s": pytest.approx(1.728),
    }
    report = {
        "change_id": change["id"],
        "assistance_left": 0.69,
        "assistance_right": 0.4,
        "gait_period_s": 1.73,
    }
    url = f"{API}/sessions/{running_session_id}/settings/applied"
    assert client.post(url, json=report, headers=therapist_headers).status_code == 401  # users cannot
    applied = client.post(url, json=report, headers=device.headers)
    assert applied.status_code == 200, applied.text
    assert applied.json()["state"] == "APPLIED"
    session = client.get(f"{API}/sessions/{running_session_id}", headers=viewer_headers).json()
    assert session["requested"]["assistance_left_pct"] == 70.0
    assert session["applied"]["assistance_left_pct"] == 69.0
    assert session["applied"]["gait_period_s"] == 1.73
    assert session["applied_at"] is not None
    entry = db.scalars(select(AuditEntry).where(AuditEntry.action == "session.settings")).one()
    assert entry.old == {
        "assistance_left_pct": 50.0,
        "assistance_right_pct": 50.0,
        "gait_speed_km_h": pytest.approx(2.0),
    }
    assert entry.requested == {
        "assistance_left_pct": 70.0,
        "assistance_right_pct": 40.0,
        "gait_speed_km_h": 2.5,
    }
    assert entry.actor == "therapist"


def test_a_later_read_back_supersedes_older_pending_changes(
    client: TestClient, therapist_headers: Headers, device: DeviceHandle, running_session_id: int
) -> None:
    first = set_settings(client, therapist_headers, running_session_id, 60, 50, 2.0).json()
    second = set_settings(client, therapist_headers, running_session_id, 70, 50, 2.0).json()
    report = {
        "change_id": second["id"],
        "assistance_left": 0.7,
        "assistance_right": 0.5,
        "gait_period_s": 2.16,
    }
    client.post(f"{API}/sessions/{running_session_id}/settings/applied", json=report, headers=device.headers)
    changes = client.get(
        f"{API}/sessions/{running_session_id}/settings/changes", headers=therapist_headers
    ).json()
    states = {change["id"]: change["state"] for change in changes["data"]}
    assert states[first["id"]] == "SUPERSEDED"
    assert states[second["id"]] == "APPLIED"


def test_another_device_cannot_report_for_this_session(
    client: TestClient, admin_headers: Headers, therapist_headers: Headers, running_session_id: int
) -> None:
    intruder = register_device(client, admin_headers, serial="CW2-0666")
    change = set_settings(client, therapist_headers, running_session_id, 60, 50, 2.0).json()
    report = {
        "change_id": change["id"],
        "assistance_left": 0.6,
        "assistance_right": 0.5,
        "gait_period_s": 2.16,
    }
    url = f"{API}/sessions/{running_session_id}/settings/applied"
    assert client.post(url, json=report, headers=intruder.headers).status_code == 404


def test_only_the_controller_changes_settings_and_only_while_active(
    client: TestClient,
    therapist_headers: Headers,
    therapist2_headers: Headers,
    viewer_headers: Headers,
    running_session_id: int,
) -> None:
    assert set_settings(client, viewer_headers, running_session_id, 60, 50, 2.0).status_code == 403
    refused = set_settings(client, therapist2_headers, running_session_id, 60, 50, 2.0)
    assert refused.status_code == 409
    assert "take control first" in refused.json()["detail"]
    client.post(f"{API}/sessions/{running_session_id}/take-control", headers=therapist2_headers)
    assert set_settings(client, therapist2_headers, running_session_id, 60, 50, 2.0).status_code == 202
    assert set_settings(client, therapist_headers, running_session_id, 60, 50, 2.0).status_code == 409
    client.post(f"{API}/sessions/{running_session_id}/stop", headers=viewer_headers)
    stopped = set_settings(client, therapist2_headers, running_session_id, 60, 50, 2.0)
    assert stopped.status_code == 409
    assert "only while RUNNING or PAUSED" in stopped.json()["detail"]


def test_initial_settings_outside_the_prescription_are_refused(
    client: TestClient, therapist_headers: Headers, patient_id: int, device: DeviceHandle
) -> None:
    body = {"patient_id": patient_id, "device_id": device.id, "assistance_left_pct": 10}
    error = _error(client.post(f"{API}/sessions", json=body, headers=therapist_headers))
    assert (error["type"], error["loc"], error["bound"]) == (
        "prescription",
        ["body", "assistance_left_pct"],
        {"min": 20.0, "max": 90.0},
    )
