"""Helpers shared by the server tests (imported as ``tests.server.server_helpers``)."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from typing import Any

import httpx
import uvicorn
from fastapi import FastAPI
from fastapi.testclient import TestClient
from sqlalchemy import select

from cowalk.link_protocol import Ack, AppliedValues, CommandOutcome
from server.core.config import Settings
from server.core.security import hash_password, new_token, token_sha256
from server.db.models import CommandKind, CommandState, DeviceCommand, LoginToken, Role, User
from server.services import command_outcomes
from server.serving import uvicorn_config

API = "/api/v1"
PASSWORD = "correct horse battery"
Headers = dict[str, str]


class FakeClock:
    """A UTC clock that only moves when told to."""

    def __init__(self) -> None:
        self.now = datetime(2026, 3, 1, 9, 0, tzinfo=UTC)

    def __call__(self) -> datetime:
        return self.now

    def advance(self, seconds: float) -> None:
        self.now += timedelta(seconds=seconds)


def login(client: TestClient, username: str, password: str = PASSWORD) -> Headers:
    """Logs in and returns bearer headers; the cookie jar is cleared so tests control auth explicitly."""
    response = client.post(f"{API}/auth/login", json={"username": username, "password": password})
    assert response.status_code == 200, response.text
    client.cookies.clear()
    return {"Authorization": f"Bearer {response.json()['access_token']}"}


@dataclass
class DeviceHandle:
    """A registered device: its id and the headers that authenticate as it."""

    id: int
    headers: Headers


def register_device(client: TestClient, admin_headers: Headers, serial: str = "CW2-0001") -> DeviceHandle:
    response = client.post(f"{API}/devices", json={"name": "Ward 3", "serial": serial}, headers=admin_headers)
    assert response.status_code == 201, response.text
    body = response.json()
    return DeviceHandle(body["id"], {"X-Device-Token": body["token"]})


def new_session(
    client: TestClient, headers: Headers, patient_id: int, device_id: int, **settings: float
) -> int:
    body = {"patient_id": patient_id, "device_id": device_id, **settings}
    response = client.post(f"{API}/sessions", json=body, headers=headers)
    assert response.status_code == 201, response.text
    return int(response.json()["id"])


def set_settings(
    client: TestClient, headers: Headers, session_id: int, left: float, right: float, speed: float
) -> httpx.Response:
    body = {"assistance_left_pct": left, "assistance_right_pct": right, "gait_speed_km_h": speed}
    return client.put(f"{API}/sessions/{session_id}/settings", json=body, headers=headers)


PATIENT = {
    "body_mass_kg": 62.0,
    "height_m": 1.70,
    "paretic_side": "left",
    "stride_length_m": 1.2,
    "assistance_left_min": 0.2,
    "assistance_left_max": 0.9,
    "assistance_right_min": 0.0,
    "assistance_right_max": 0.6,
    "gait_speed_min_km_h": 1.5,
    "gait_speed_max_km_h": 3.0,
}
"""Stride 1.2 m: the device's hard speed range is 1.08-4.8 km/h (gait period 4.0-0.9 s)."""


PASSWORD_HASH = hash_password(PASSWORD)
"""Hashed once: fixtures skip scrypt (the auth tests exercise the real paths)."""


def make_user(app: FastAPI, clock: FakeClock, username: str, role: Role) -> None:
    with app.state.session_factory() as session:
        session.add(User(username=username, password_hash=PASSWORD_HASH, role=role, created_at=clock()))
        session.commit()


def token_headers(app: FastAPI, clock: FakeClock, username: str) -> Headers:
    """Bearer headers for a login session opened directly in the database (no scrypt)."""
    token = new_token()
    with app.state.session_factory() as session:
        user = session.scalars(select(User).where(User.username == username)).one()
        expires_at = clock() + app.state.settings.token_lifetime
        session.add(
            LoginToken(
                token_sha256=token_sha256(token), user_id=user.id, created_at=clock(), expires_at=expires_at
            )
        )
        session.commit()
    return {"Authorization": f"Bearer {token}"}


def pending_commands(app: FastAPI, session_id: int | None = None) -> list[DeviceCommand]:
    """The PENDING outbox rows (of one session, or all), in the order the link delivers them."""
    with app.state.session_factory() as db:
        query = select(DeviceCommand).where(DeviceCommand.state == CommandState.PENDING)
        if session_id is not None:
            query = query.where(DeviceCommand.session_id == session_id)
        rows = db.scalars(query.order_by(DeviceCommand.priority, DeviceCommand.id)).all()
        db.expunge_all()
        return list(rows)


def device_answers(
    app: FastAPI,
    session_id: int,
    outcome: CommandOutcome = CommandOutcome.APPLIED,
    error: str | None = None,
) -> list[dict[str, Any]]:
    """The device's answers to the session's pending commands, as its link hands them to the server.

    An applied command reads back exactly what it asked (a device that reached every value); the answers
    go through ``command_outcomes.settle_ack``, the function the link calls for each ``ack``.

    Returns:
        The hub events the answers produced.
    """
    events: list[dict[str, Any]] = []
    for command in pending_commands(app, session_id):
        settings = (command.payload or {}).get("settings")
        applied = None
        if outcome is CommandOutcome.APPLIED and settings is not None:
            applied = AppliedValues(**settings, walking=command.kind is not CommandKind.PAUSE)
        ack = Ack(id=command.id, outcome=outcome, applied=applied, error=error)
        with app.state.session_factory() as db:
            events += command_outcomes.settle_ack(db, app.state.clock, command.device_id, ack)
    return events


def start_running(client: TestClient, headers: Headers, app: FastAPI, session_id: int) -> None:
    """START, and the device's answer that it walks: the session is RUNNING."""
    response = client.post(f"{API}/sessions/{session_id}/start", headers=headers)
    assert response.status_code == 200, response.text
    device_answers(app, session_id)
    assert client.get(f"{API}/sessions/{session_id}", headers=headers).json()["state"] == "RUNNING"


SERVER_START_TIMEOUT_S = 20.0
SERVER_STOP_TIMEOUT_S = 10.0


@contextmanager
def served(app: FastAPI, settings: Settings) -> Iterator[int]:
    """``app`` served by uvicorn as ``cowalk serve`` configures it, on 127.0.0.1 (an ephemeral port).

    Yields:
        The port; the server is stopped and its thread joined on exit.
    """
    listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    listener.bind(("127.0.0.1", 0))
    server = uvicorn.Server(uvicorn_config(app, settings, log_level="warning", lifespan="on"))
    thread = threading.Thread(target=server.run, kwargs={"sockets": [listener]}, daemon=True)
    thread.start()
    try:
        deadline = time.monotonic() + SERVER_START_TIMEOUT_S
        while not server.started:
            assert thread.is_alive() and time.monotonic() < deadline, "the server did not start"
            time.sleep(0.02)
        yield int(listener.getsockname()[1])
    finally:
        server.should_exit = True
        thread.join(timeout=SERVER_STOP_TIMEOUT_S)
        listener.close()
    assert not thread.is_alive(), "the server did not stop"
