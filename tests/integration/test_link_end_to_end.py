"""End to end on loopback: uvicorn with the app, the simulated orthosis in real time, bridge and link."""

from __future__ import annotations

import json
import socket
import threading
import time
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import pytest
import uvicorn
from fastapi import FastAPI
from sqlalchemy import select
from websockets.sync.client import connect

from cowalk.simulator.orthosis import SimulationConfig
from device_bridge.bridge import Bridge
from device_bridge.server_link import ServerLink
from orthosis_sim import RealtimeRunner, SimulatedDevice
from server.core.config import Settings
from server.db.models import CommandKind, CommandState, DeviceCommand, Role
from server.device_link.supervisor import LinkState
from server.main import create_app
from server.services.accounts import create_user
from tests.server.server_helpers import API, PASSWORD, PATIENT

LOST_TIMEOUT_S = 1.0


def _until(condition: Callable[[], bool], timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.05)
    return condition()


@dataclass
class Served:
    app: FastAPI
    base_url: str


@pytest.fixture
def served(tmp_path: Path) -> Iterator[Served]:
    """The app under uvicorn on 127.0.0.1, an ephemeral port, in a thread; a 1 s link-lost timeout."""
    app = create_app(Settings(data_dir=tmp_path, link_keepalive_s=0.3, link_lost_timeout_s=LOST_TIMEOUT_S))
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    config = uvicorn.Config(app, ws="websockets-sansio", log_level="warning", lifespan="on")
    server = uvicorn.Server(config)
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    try:
        assert _until(lambda: server.started, 10.0)
        yield Served(app, f"127.0.0.1:{port}")
    finally:
        server.should_exit = True
        thread.join(timeout=10.0)
        sock.close()


@pytest.fixture
def device() -> Iterator[SimulatedDevice]:
    dev = SimulatedDevice.on_virtual_buses(f"e2e-{uuid.uuid4().hex[:8]}", SimulationConfig(seed=2))
    yield dev
    dev.close()


def _login(http: httpx.Client, username: str) -> dict[str, str]:
    response = http.post(f"{API}/auth/login", json={"username": username, "password": PASSWORD})
    assert response.status_code == 200, response.text
    http.cookies.clear()
    return {"Authorization": f"Bearer {response.json()['access_token']}"}


def _prepare(served: Served, http: httpx.Client) -> tuple[dict[str, str], str, int]:
    """Accounts, a registered device, a patient and a started session: (therapist headers, token, session)."""
    with served.app.state.session_factory() as db:
        create_user(db, served.app.state.clock, "admin", PASSWORD, Role.ADMIN, actor=None)
        create_user(db, served.app.state.clock, "therapist", PASSWORD, Role.THERAPIST, actor=None)
    admin, therapist = _login(http, "admin"), _login(http, "therapist")
    registered = http.post(f"{API}/devices", json={"name": "Ward 3", "serial": "CW2-0001"}, headers=admin)
    assert registered.status_code == 201, registered.text
    device_id, token = registered.json()["id"], registered.json()["token"]
    patient = http.post(f"{API}/patients", json=PATIENT, headers=therapist).json()["id"]
    body = {
        "patient_id": patient,
        "device_id": device_id,
        "assistance_left_pct": 50.0,
        "gait_speed_km_h": 2.0,
    }
    session = http.post(f"{API}/sessions", json=body, headers=therapist).json()["id"]
    assert http.post(f"{API}/sessions/{session}/start", headers=therapist).status_code == 200
    return therapist, token, session


def _applied(http: httpx.Client, headers: dict[str, str], session_id: int) -> dict[str, Any] | None:
    applied: dict[str, Any] | None = http.get(f"{API}/sessions/{session_id}", headers=headers).json()[
        "applied"
    ]
    return applied


def _commands(served: Served) -> list[DeviceCommand]:
    with served.app.state.session_factory() as db:
        return list(db.scalars(select(DeviceCommand).order_by(DeviceCommand.id)))


def test_a_therapist_sets_assistance_sees_it_applied_stops_and_a_dead_bridge_raises_the_link_alarm(
    served: Served, device: SimulatedDevice
) -> None:
    spec = "virtual:" + device.channel_of("right").removesuffix("-right")
    with httpx.Client(base_url=f"http://{served.base_url}", timeout=10.0) as http, RealtimeRunner(device):
        therapist, token, session_id = _prepare(served, http)
        bridge = Bridge.open(spec)
        bridge.start()
        link = ServerLink(bridge, f"ws://{served.base_url}{API}/devices/link", token, serial="CW2-0001")
        link.start()
        try:
            # START's settings reach the device and come back as applied.
            assert _until(lambda: _applied(http, therapist, session_id) is not None, 10.0)
            assert _until(lambda: abs(device.orthosis.applied_settings().assistance_left - 0.5) < 1e-3, 5.0)

            # A browser watches: telemetry arrives at <= 50 Hz.
            live_url = f"ws://{served.base_url}{API}/sessions/{session_id}/live"
            with connect(live_url, additional_headers=therapist, proxy=None) as viewer:
                assert json.loads(viewer.recv(timeout=5.0))["type"] == "hello"
                frames = []
                deadline = time.monotonic() + 1.0
                while time.monotonic() < deadline:
                    message = json.loads(viewer.recv(timeout=5.0))
                    if message["type"] == "telemetry":
                        frames.append(message)
                assert 10 <= len(frames) <= 55
                assert frames[-1]["values"]["right_hip_desired_rad"] is not None

            # The therapist changes assistance; it shows as applied once the device reads it back.
            body = {"assistance_left_pct": 60.0, "assistance_right_pct": 60.0, "gait_speed_km_h": 2.0}
            change = http.put(f"{API}/sessions/{session_id}/settings", json=body, headers=therapist)
            assert change.status_code == 202, change.text
            assert _until(
                lambda: (_applied(http, therapist, session_id) or {}).get("assistance_left_pct") == 60.0, 5.0
            )
            assert _until(lambda: abs(device.orthosis.applied_settings().assistance_left - 0.6) < 1e-3, 5.0)

            # A browser that never reads stalls only its own sender: ingest keeps the device's 1 kHz.
            counters = served.app.state.device_links.counters(link.stats.device_id)
            with connect(live_url, additional_headers=therapist, proxy=None, max_queue=1, close_timeout=0.5):
                before, started = counters.samples, time.monotonic()
                time.sleep(1.5)
                ingested_hz = (counters.samples - before) / (time.monotonic() - started)
            assert ingested_hz > 800

            # STOP: the device stands, the command is acknowledged.
            assert http.post(f"{API}/sessions/{session_id}/stop", headers=therapist).status_code == 200
            assert _until(lambda: not device.orthosis.applied_settings().walking, 3.0)
            stops = [c for c in _commands(served) if c.kind is CommandKind.STOP]
            assert _until(lambda: all(c.state is CommandState.ACKED for c in _commands(served)), 3.0)
            assert len(stops) == 1
            assert link.stats.samples_sent > 1000
        finally:
            link.close()  # the bridge side goes away
            bridge.stop()
            bridge.close()
        links = served.app.state.device_links
        device_id = link.stats.device_id
        assert device_id is not None
        killed_at = time.monotonic()
        assert _until(lambda: links.state(device_id) is LinkState.LOST, LOST_TIMEOUT_S + 3.0)
        assert time.monotonic() - killed_at <= LOST_TIMEOUT_S + 1.0
        admin = _login(http, "admin")
        alarms = http.get(f"{API}/alarms", params={"device_id": device_id}, headers=admin).json()["data"]
        assert any(alarm["text"].startswith("Device link silent") for alarm in alarms)


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port: int = probe.getsockname()[1]
        return port


def test_without_a_server_samples_are_dropped_and_a_command_queued_meanwhile_expires_unapplied(
    served: Served, device: SimulatedDevice
) -> None:
    spec = "virtual:" + device.channel_of("right").removesuffix("-right")
    with httpx.Client(base_url=f"http://{served.base_url}", timeout=10.0) as http, RealtimeRunner(device):
        therapist, token, session_id = _prepare(served, http)  # START waits in the outbox
        queued_at = time.monotonic()
        bridge = Bridge.open(spec)
        bridge.start()
        try:
            nowhere = ServerLink(bridge, f"ws://127.0.0.1:{_free_port()}{API}/devices/link", token)
            with nowhere:
                assert _until(lambda: nowhere.stats.samples_dropped > 500, 5.0)
                assert not nowhere.stats.connected
            time.sleep(max(0.0, 2.5 - (time.monotonic() - queued_at)))
            with ServerLink(bridge, f"ws://{served.base_url}{API}/devices/link", token) as link:
                assert _until(lambda: link.stats.commands_expired == 1, 5.0)
                assert _until(lambda: all(c.state is CommandState.ACKED for c in _commands(served)), 3.0)
                assert link.stats.commands_applied == 0
                assert device.orthosis.applied_settings().assistance_left == pytest.approx(
                    1.0
                )  # not START's 0.5
                assert _applied(http, therapist, session_id) is None
        finally:
            bridge.stop()
            bridge.close()
