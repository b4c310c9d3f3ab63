"""Control-loop latencies on the real stack: STOP to every screen and to the device, a setting to applied.

uvicorn with the app on 127.0.0.1 (in this process), the simulated orthosis in real time on virtual buses,
the bridge and its link, and two browsers on the session's live stream. Measured on an idle machine and
with a busy loop on every core. Figures are printed, never asserted.

* STOP -> every screen: from the STOP request leaving the client to the slower of the two browsers getting
  the session's ``session`` event (aim <= 1 s).
* STOP -> device standing: to the simulated controller's ``walking`` going false.
* setting -> applied: from the settings request to a browser's ``settings_applied`` (the controller ramps
  assistance at its own rate: this includes the ramp, not only the messaging).
"""

from __future__ import annotations

import json
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import httpx
import uvicorn
from websockets.sync.client import ClientConnection, connect

from benchmarks.common import report
from cowalk.simulator.orthosis import SimulationConfig
from device_bridge.bridge import Bridge
from device_bridge.server_link import ServerLink
from orthosis_sim import RealtimeRunner, SimulatedDevice
from server.core.config import Settings
from server.db.models import Role
from server.main import create_app
from server.services.accounts import create_user

API = "/api/v1"
PASSWORD = "benchmark password"
REPEATS = 5
PATIENT = {
    "body_mass_kg": 62.0,
    "height_m": 1.70,
    "paretic_side": "left",
    "stride_length_m": 1.2,
    "assistance_left_min": 0.0,
    "assistance_left_max": 1.0,
    "assistance_right_min": 0.0,
    "assistance_right_max": 1.0,
    "gait_speed_min_km_h": 1.5,
    "gait_speed_max_km_h": 3.0,
}
WAIT_S = 30.0


def _until(condition: Callable[[], bool], timeout_s: float = WAIT_S) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.005)
    return condition()


@contextmanager
def _busy_loops(n: int) -> Iterator[None]:
    loops = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]
    try:
        yield
    finally:
        for loop in loops:
            loop.kill()
            loop.wait(timeout=10.0)


@contextmanager
def _stack(data_dir: Path) -> Iterator[tuple[str, httpx.Client, dict[str, str], SimulatedDevice]]:
    app = create_app(Settings(data_dir=data_dir))
    listener = socket.create_server(("127.0.0.1", 0))
    port = listener.getsockname()[1]
    server = uvicorn.Server(uvicorn.Config(app, ws="websockets-sansio", log_level="warning", lifespan="on"))
    thread = threading.Thread(target=server.run, kwargs={"sockets": [listener]}, daemon=True)
    thread.start()
    device = SimulatedDevice.on_virtual_buses(f"bench-{uuid.uuid4().hex[:8]}", SimulationConfig(seed=3))
    base = f"127.0.0.1:{port}"
    try:
        assert _until(lambda: server.started)
        with app.state.session_factory() as db:
            create_user(db, app.state.clock, "admin", PASSWORD, Role.ADMIN, actor=None)
            create_user(db, app.state.clock, "therapist", PASSWORD, Role.THERAPIST, actor=None)
        with httpx.Client(base_url=f"http://{base}", timeout=30.0) as http, RealtimeRunner(device):
            headers = {}
            for user in ("admin", "therapist"):
                token = http.post(f"{API}/auth/login", json={"username": user, "password": PASSWORD})
                headers[user] = {"Authorization": f"Bearer {token.json()['access_token']}"}
                http.cookies.clear()
            registered = http.post(
                f"{API}/devices", json={"name": "Bench", "serial": "CW2-B"}, headers=headers["admin"]
            )
            bridge = Bridge.open("virtual:" + device.channel_of("right").removesuffix("-right"))
            bridge.start()
            link = ServerLink(bridge, f"ws://{base}{API}/devices/link", registered.json()["token"])
            link.start()
            try:
                headers["device_id"] = str(registered.json()["id"])
                yield base, http, headers, device
            finally:
                link.close()
                bridge.stop()
                bridge.close()
    finally:
        device.close()
        server.should_exit = True
        thread.join(timeout=10.0)
        listener.close()


class Screen:
    """One browser on the session's live stream, noting when each event type first arrives."""

    def __init__(self, base: str, session_id: int, headers: dict[str, str]) -> None:
        self.ws: ClientConnection = connect(
            f"ws://{base}{API}/sessions/{session_id}/live", additional_headers=headers, proxy=None
        )
        self.seen: dict[str, float] = {}
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        try:
            for text in self.ws:
                message = json.loads(text)
                key = f"{message.get('type')}:{message.get('cause', '')}"
                self.seen.setdefault(key, time.perf_counter())
        except Exception:  # the socket closes at the end of a round
            return

    def close(self) -> None:
        self.ws.close()
        self._thread.join(timeout=5.0)


def _round(
    base: str, http: httpx.Client, headers: dict[str, str], device: SimulatedDevice
) -> tuple[float, float, float]:
    therapist = headers["therapist"]
    patient = http.post(f"{API}/patients", json=PATIENT, headers=therapist).json()["id"]
    body = {"patient_id": patient, "device_id": int(headers["device_id"]), "assistance_left_pct": 60.0}
    session_id = http.post(f"{API}/sessions", json=body, headers=therapist).json()["id"]
    http.post(f"{API}/sessions/{session_id}/start", headers=therapist)
    assert _until(
        lambda: http.get(f"{API}/sessions/{session_id}", headers=therapist).json()["state"] == "RUNNING"
    )
    changes_url = f"{API}/sessions/{session_id}/settings/changes"
    # START's own settings settle first (the period waits for a heel strike): they are not what is timed.
    assert _until(lambda: http.get(changes_url, headers=therapist).json()["data"][-1]["state"] == "APPLIED")
    screens = [Screen(base, session_id, therapist) for _ in range(2)]
    try:
        time.sleep(0.5)
        for screen in screens:
            screen.seen.clear()
        change = {"assistance_left_pct": 70.0, "assistance_right_pct": 100.0, "gait_speed_km_h": 1.5}
        sent = time.perf_counter()
        http.put(f"{API}/sessions/{session_id}/settings", json=change, headers=therapist)
        assert _until(lambda: "settings_applied:" in screens[0].seen)
        applied_s = screens[0].seen["settings_applied:"] - sent
        sent = time.perf_counter()
        http.post(f"{API}/sessions/{session_id}/stop", headers=therapist)
        assert _until(lambda: not device.orthosis.applied_settings().walking)
        standing_s = time.perf_counter() - sent
        assert _until(lambda: all("session:stop" in screen.seen for screen in screens))
        screens_s = max(screen.seen["session:stop"] for screen in screens) - sent
    finally:
        for screen in screens:
            screen.close()
    return screens_s, standing_s, applied_s


def _figures(label: str, rounds: list[tuple[float, float, float]]) -> None:
    for index, (name, aim_s) in enumerate(
        (("STOP -> every screen", 1.0), ("STOP -> device standing", 1.0), ("setting -> applied", 5.0))
    ):
        values = sorted(r[index] for r in rounds)
        worst = values[-1]
        figure = f"{statistics.median(values) * 1000:.0f} / {worst * 1000:.0f} ms"
        report(f"{name} ({label}, median / max)", figure, f"<= {aim_s:g} s", aim_s / max(worst, 1e-9))


def run() -> None:
    """Print the control-loop latencies, idle and loaded."""
    with tempfile.TemporaryDirectory() as tmp:
        with _stack(Path(tmp) / "idle") as (base, http, headers, device):
            idle = [_round(base, http, headers, device) for _ in range(REPEATS)]
        _figures("idle", idle)
        with _busy_loops(2), _stack(Path(tmp) / "loaded") as (base, http, headers, device):
            loaded = [_round(base, http, headers, device) for _ in range(REPEATS)]
        _figures("2 busy loops", loaded)


if __name__ == "__main__":
    run()
