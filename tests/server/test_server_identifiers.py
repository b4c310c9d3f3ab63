"""Names and identifiers a person reads refuse invisible and control characters, with a 422 in plain words."""

from __future__ import annotations

import pytest
from fastapi import FastAPI

from server.services import accounts
from tests.server.server_helpers import API, PASSWORD, DeviceHandle, Headers, TestClient

INVISIBLE = [
    ("\u202e", "RIGHT-TO-LEFT OVERRIDE"),
    ("\u2066", "LEFT-TO-RIGHT ISOLATE"),
    ("\u200b", "ZERO WIDTH SPACE"),
    ("\u200d", "ZERO WIDTH JOINER"),
    ("\ufeff", "ZERO WIDTH NO-BREAK SPACE"),
    ("\u00ad", "SOFT HYPHEN"),
    ("\u0007", "U+0007 (control character)"),
]
"""Characters from Unicode's Cf (format) and Cc (control) categories, with what the refusal must name."""


def _messages(response_json: dict[str, list[dict[str, str]]]) -> str:
    return " ".join(item["msg"] for item in response_json["detail"])


@pytest.mark.parametrize(("char", "named"), INVISIBLE)
def test_a_device_name_with_an_invisible_character_is_refused_naming_it(
    client: TestClient, admin_headers: Headers, char: str, named: str
) -> None:
    body = {"name": f"Ward{char}3", "serial": "CW2-0009"}
    response = client.post(f"{API}/devices", json=body, headers=admin_headers)
    assert response.status_code == 422
    message = _messages(response.json())
    assert named in message
    assert "invisible or control characters" in message
    assert client.get(f"{API}/devices", headers=admin_headers).json()["count"] == 0


def test_a_right_to_left_override_in_a_username_is_refused_in_plain_words_not_as_a_pattern(
    client: TestClient, admin_headers: Headers
) -> None:
    body = {"username": "admin\u202egnp.exe", "password": PASSWORD, "role": "viewer"}
    response = client.post(f"{API}/users", json=body, headers=admin_headers)
    assert response.status_code == 422
    message = _messages(response.json())
    assert "U+202E RIGHT-TO-LEFT OVERRIDE" in message
    assert "pattern" not in message
    assert response.json()["detail"][0]["type"] == "invisible_character"


def test_a_serial_and_an_alarm_bus_with_invisible_characters_are_refused(
    client: TestClient, admin_headers: Headers, device: DeviceHandle
) -> None:
    response = client.post(
        f"{API}/devices", json={"name": "Ward 4", "serial": "CW2\u200b-0002"}, headers=admin_headers
    )
    assert response.status_code == 422
    assert "ZERO WIDTH SPACE" in _messages(response.json())
    alarm = {"code": 0xFF01, "bus": "left\u202e"}
    assert client.post(f"{API}/devices/alarms", json=alarm, headers=device.headers).status_code == 422


def test_a_login_name_with_invisible_characters_is_refused_before_it_reaches_the_audit_trail(
    client: TestClient, admin_headers: Headers
) -> None:
    response = client.post(f"{API}/auth/login", json={"username": "adm\u2067in", "password": "x"})
    assert response.status_code == 422
    entries = client.get(f"{API}/audit", headers=admin_headers).json()["data"]
    assert not [entry for entry in entries if entry["action"] == "auth.login"]


def test_the_cli_refuses_such_an_admin_name_too(app: FastAPI) -> None:
    with app.state.session_factory() as session, pytest.raises(ValueError, match="RIGHT-TO-LEFT OVERRIDE"):
        accounts.create_admin(session, "root\u202e", "a long admin password")


def test_letters_of_any_script_and_ordinary_punctuation_stay_allowed(
    client: TestClient, admin_headers: Headers
) -> None:
    body = {"name": "Station Müller – 東 3 (Ärztin)", "serial": "CW2-0003"}
    response = client.post(f"{API}/devices", json=body, headers=admin_headers)
    assert response.status_code == 201
    assert response.json()["name"] == body["name"]
