"""Cross-site requests: a cookie-authenticated state change must come from the server's own origin."""

from __future__ import annotations

import pytest

from server.core.config import SESSION_COOKIE_NAME, Settings
from server.main import create_app
from tests.server.server_helpers import API, DeviceHandle, FakeClock, Headers, TestClient

OWN_ORIGIN = "http://testserver"
"""The TestClient's server as a browser on the dashboard's page would name it."""
OTHER_PORT = "http://testserver:8081"
"""Same host (same site, so SameSite=Strict sends the cookie), another port: another origin."""


def _use_cookie(client: TestClient, headers: Headers) -> None:
    """Authenticate ``client`` by the session cookie only, as a browser does."""
    client.cookies.set(SESSION_COOKIE_NAME, headers["Authorization"].removeprefix("Bearer "))


def _state(client: TestClient, headers: Headers, session_id: int) -> str:
    return str(client.get(f"{API}/sessions/{session_id}", headers=headers).json()["state"])


@pytest.mark.parametrize("action", ["start", "pause", "resume", "stop", "take-control"])
def test_session_actions_by_cookie_from_another_port_are_refused_and_change_nothing(
    client: TestClient, therapist_headers: Headers, running_session_id: int, action: str
) -> None:
    _use_cookie(client, therapist_headers)
    response = client.post(f"{API}/sessions/{running_session_id}/{action}", headers={"Origin": OTHER_PORT})
    assert response.status_code == 403
    assert OTHER_PORT in response.json()["detail"]
    assert _state(client, therapist_headers, running_session_id) == "RUNNING"


def test_a_cookie_request_without_origin_or_referer_is_refused(
    client: TestClient, therapist_headers: Headers, running_session_id: int
) -> None:
    _use_cookie(client, therapist_headers)
    response = client.post(f"{API}/sessions/{running_session_id}/pause")
    assert response.status_code == 403
    assert "Origin or Referer" in response.json()["detail"]
    assert _state(client, therapist_headers, running_session_id) == "RUNNING"


def test_stop_by_cookie_from_the_dashboards_own_origin_or_referer_passes(
    client: TestClient, therapist_headers: Headers, running_session_id: int, session_id: int
) -> None:
    _use_cookie(client, therapist_headers)
    referer = {"Referer": f"{OWN_ORIGIN}/#/sessions/{running_session_id}"}
    assert client.post(f"{API}/sessions/{running_session_id}/pause", headers=referer).status_code == 200
    response = client.post(f"{API}/sessions/{running_session_id}/stop", headers={"Origin": OWN_ORIGIN})
    assert response.status_code == 200, response.text
    assert _state(client, therapist_headers, running_session_id) == "STOPPED"


def test_a_referer_from_another_port_is_refused_like_an_origin(
    client: TestClient, therapist_headers: Headers, running_session_id: int
) -> None:
    _use_cookie(client, therapist_headers)
    response = client.post(
        f"{API}/sessions/{running_session_id}/stop", headers={"Referer": f"{OTHER_PORT}/x"}
    )
    assert response.status_code == 403
    assert _state(client, therapist_headers, running_session_id) == "RUNNING"


def test_alarm_acknowledge_device_revoke_and_logout_by_cookie_from_another_port_are_refused(
    client: TestClient, admin_headers: Headers, device: DeviceHandle
) -> None:
    alarm = client.post(f"{API}/devices/alarms", json={"code": 0xFF01}, headers=device.headers).json()
    _use_cookie(client, admin_headers)
    foreign = {"Origin": OTHER_PORT}
    assert client.post(f"{API}/alarms/{alarm['id']}/ack", headers=foreign).status_code == 403
    assert client.post(f"{API}/devices/{device.id}/revoke", headers=foreign).status_code == 403
    assert client.post(f"{API}/auth/logout", headers=foreign).status_code == 403
    client.cookies.clear()
    assert client.get(f"{API}/alarms/{alarm['id']}", headers=admin_headers).json()["acknowledged_at"] is None
    assert client.get(f"{API}/devices/{device.id}", headers=admin_headers).json()["revoked_at"] is None
    assert client.get(f"{API}/users/me", headers=admin_headers).status_code == 200  # not logged out


def test_put_and_patch_by_cookie_from_another_port_are_refused(
    client: TestClient, therapist_headers: Headers, patient_id: int
) -> None:
    _use_cookie(client, therapist_headers)
    body = {"gait_speed_max_km_h": 2.5}
    response = client.patch(f"{API}/patients/{patient_id}", json=body, headers={"Origin": OTHER_PORT})
    assert response.status_code == 403
    client.cookies.clear()
    patient = client.get(f"{API}/patients/{patient_id}", headers=therapist_headers).json()
    assert patient["gait_speed_max_km_h"] == 3.0


def test_bearer_requests_are_not_affected_by_the_origin(
    client: TestClient, therapist_headers: Headers, running_session_id: int
) -> None:
    headers = {**therapist_headers, "Origin": OTHER_PORT}
    response = client.post(f"{API}/sessions/{running_session_id}/stop", headers=headers)
    assert response.status_code == 200
    assert response.json()["state"] == "STOPPED"


def test_a_login_posted_from_another_origin_is_refused_but_scripts_without_origin_log_in(
    client: TestClient, admin_headers: Headers
) -> None:
    body = {"username": "admin", "password": "correct horse battery"}
    assert client.post(f"{API}/auth/login", json=body, headers={"Origin": "null"}).status_code == 403
    assert client.post(f"{API}/auth/login", json=body, headers={"Origin": OTHER_PORT}).status_code == 403
    assert client.post(f"{API}/auth/login", json=body).status_code == 200


def test_a_configured_allowed_origin_passes(
    settings: Settings, clock: FakeClock, therapist_headers: Headers, running_session_id: int
) -> None:
    allowed = "https://ward.example:8443"
    app = create_app(settings.model_copy(update={"allowed_origins": [allowed]}), clock=clock)
    with TestClient(app) as other:
        _use_cookie(other, therapist_headers)
        assert (
            other.post(
                f"{API}/sessions/{running_session_id}/pause", headers={"Origin": OTHER_PORT}
            ).status_code
            == 403
        )
        response = other.post(f"{API}/sessions/{running_session_id}/stop", headers={"Origin": allowed})
        assert response.status_code == 200
        assert response.json()["state"] == "STOPPED"


def test_a_login_carrying_a_stale_cookie_needs_no_origin_since_it_is_not_authenticated_by_it(
    client: TestClient, admin_headers: Headers
) -> None:
    _use_cookie(client, admin_headers)
    body = {"username": "admin", "password": "correct horse battery"}
    assert client.post(f"{API}/auth/login", json=body).status_code == 200
    assert client.post(f"{API}/auth/login", json=body, headers={"Origin": OTHER_PORT}).status_code == 403
