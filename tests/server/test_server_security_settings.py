"""Security settings: the Secure cookie off loopback, no wildcard origin."""

from __future__ import annotations

from pathlib import Path

import pytest
from fastapi import FastAPI
from pydantic import ValidationError

from server.core.config import Settings
from server.db.models import Role
from server.main import create_app
from tests.server.server_helpers import API, PASSWORD, FakeClock, TestClient, make_user


@pytest.mark.parametrize(
    ("bind_host", "secure"),
    [("127.0.0.1", False), ("localhost", False), ("::1", False), ("0.0.0.0", True), ("192.168.4.20", True)],
)
def test_the_cookie_is_secure_by_default_unless_the_server_listens_on_loopback(
    bind_host: str, secure: bool
) -> None:
    assert Settings(bind_host=bind_host).session_cookie_secure is secure


def test_an_explicit_cookie_secure_overrides_the_default(monkeypatch: pytest.MonkeyPatch) -> None:
    assert Settings(bind_host="0.0.0.0", cookie_secure=False).session_cookie_secure is False
    monkeypatch.setenv("COWALK_COOKIE_SECURE", "true")
    assert Settings(bind_host="127.0.0.1").session_cookie_secure is True


def _login_cookie(app: FastAPI, clock: FakeClock) -> str:
    make_user(app, clock, "therapist", Role.THERAPIST)
    with TestClient(app) as client:
        response = client.post(f"{API}/auth/login", json={"username": "therapist", "password": PASSWORD})
    assert response.status_code == 200
    return response.headers["set-cookie"]


def test_a_server_bound_off_loopback_sets_a_secure_session_cookie(
    settings: Settings, clock: FakeClock
) -> None:
    exposed = create_app(settings.model_copy(update={"bind_host": "0.0.0.0"}), clock=clock)
    attributes = [part.strip().lower() for part in _login_cookie(exposed, clock).split(";")]
    assert "secure" in attributes


def test_a_loopback_server_sets_no_secure_flag(app: FastAPI, clock: FakeClock) -> None:
    attributes = [part.strip().lower() for part in _login_cookie(app, clock).split(";")]
    assert "secure" not in attributes and "httponly" in attributes


def test_a_wildcard_allowed_origin_is_refused_with_a_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(ValidationError, match=r"must not contain '\*'"):
        Settings(allowed_origins=["*"])
    monkeypatch.setenv("COWALK_ALLOWED_ORIGINS", '["https://ward.example", "*"]')
    with pytest.raises(ValidationError, match="any web site"):
        Settings()


@pytest.mark.parametrize("origin", ["https://ward.example/", "ward.example", "https://ward.example/app"])
def test_an_allowed_origin_must_be_an_exact_origin(origin: str) -> None:
    with pytest.raises(ValidationError, match="is not an origin"):
        Settings(allowed_origins=[origin])


def test_exact_allowed_origins_are_kept(tmp_path: Path) -> None:
    origins = ["https://ward.example", "http://10.0.0.5:8000"]
    assert Settings(data_dir=tmp_path, allowed_origins=origins).allowed_origins == origins
