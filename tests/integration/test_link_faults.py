"""Faults on the real stack: the link cut by a loopback proxy while the CPU is loaded (issue 10 §5).

uvicorn with the app, the simulated orthosis in real time on virtual buses, the bridge and its link to the
server through ``LinkProxy``; two busy-loop processes load the 2 cores (ended by their PID). Waits are on
the device's own clock or on events, never a fixed wall-clock time for something that must happen.
"""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Iterator

import httpx
import pytest

from device_bridge.bridge import Bridge
from device_bridge.server_link import ServerLink
from orthosis_sim import RealtimeRunner, SimulatedDevice
from server.db.models import CommandKind, CommandState
from tests.integration.link_proxy import LinkProxy
from tests.integration.test_link_end_to_end import (
    EVENTUALLY_S,
    Served,
    _commands,
    _prepare,
    _until,
    _until_simulated,
    device,
    served,
)
from tests.server.server_helpers import API

__all__ = ["device", "served"]  # fixtures
BUSY_LOOPS = 2


@pytest.fixture
def loaded_cpu() -> Iterator[None]:
    """Busy loops on every core for the test's duration, each ended by its PID."""
    loops = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(BUSY_LOOPS)]
    try:
        yield
    finally:
        for loop in loops:
            loop.kill()
            loop.wait(timeout=10.0)


def _session(http: httpx.Client, headers: dict[str, str], session_id: int) -> dict[str, object]:
    body: dict[str, object] = http.get(f"{API}/sessions/{session_id}", headers=headers).json()
    return body


def _link_through(proxy: LinkProxy, bridge: Bridge, token: str) -> ServerLink:
    return ServerLink(bridge, f"ws://127.0.0.1:{proxy.port}{API}/devices/link", token, serial="CW2-0001")


def test_a_stop_pressed_behind_a_cut_link_is_never_overtaken_by_the_start_before_it(
    served: Served, device: SimulatedDevice, loaded_cpu: None
) -> None:
    spec = "virtual:" + device.channel_of("right").removesuffix("-right")
    port = int(served.base_url.rsplit(":", 1)[1])
    with (
        httpx.Client(base_url=f"http://{served.base_url}", timeout=30.0) as http,
        RealtimeRunner(device),
        LinkProxy(port) as proxy,
    ):
        proxy.cut()
        therapist, token, session_id = _prepare(served, http)  # START accepted while the link is cut
        assert http.post(f"{API}/sessions/{session_id}/stop", headers=therapist).status_code == 200
        bridge = Bridge.open(spec)
        bridge.start()
        link = _link_through(proxy, bridge, token)
        link.start()
        try:
            proxy.restore()
            assert _until(lambda: link.stats.connected, EVENTUALLY_S)
            stop = next(c for c in _commands(served) if c.kind is CommandKind.STOP)
            assert _until(
                lambda: next(c for c in _commands(served) if c.id == stop.id).state is CommandState.APPLIED,
                EVENTUALLY_S,
            )
            # The device stands and stays standing for seconds of its own time.
            assert not _until_simulated(device, lambda: device.orthosis.applied_settings().walking, 3.0)
            start = next(c for c in _commands(served) if c.kind is CommandKind.START)
            assert start.state is CommandState.CANCELLED
            assert link.stats.commands_applied == 1  # the STOP, and nothing else
            assert _session(http, therapist, session_id)["state"] == "STOPPED"
        finally:
            link.close()
            bridge.stop()
            bridge.close()


def test_a_pause_that_expires_in_an_outage_leaves_the_session_running_as_the_device_is(
    served: Served, device: SimulatedDevice, loaded_cpu: None
) -> None:
    spec = "virtual:" + device.channel_of("right").removesuffix("-right")
    port = int(served.base_url.rsplit(":", 1)[1])
    deadline_s = served.app.state.settings.command_deadline_s
    with (
        httpx.Client(base_url=f"http://{served.base_url}", timeout=30.0) as http,
        RealtimeRunner(device),
        LinkProxy(port) as proxy,
    ):
        therapist, token, session_id = _prepare(served, http)
        bridge = Bridge.open(spec)
        bridge.start()
        link = _link_through(proxy, bridge, token)
        link.start()
        try:
            assert _until(lambda: _session(http, therapist, session_id)["state"] == "RUNNING", EVENTUALLY_S)
            assert _until_simulated(device, lambda: device.orthosis.applied_settings().walking, 3.0)
            proxy.cut()
            paused = http.post(f"{API}/sessions/{session_id}/pause", headers=therapist)
            assert (paused.status_code, paused.json()["pending_action"]) == (200, "pause")
            pause = next(c for c in _commands(served) if c.kind is CommandKind.PAUSE)
            assert _until(
                lambda: next(c for c in _commands(served) if c.id == pause.id).state is CommandState.EXPIRED,
                deadline_s + EVENTUALLY_S,
            )
            session = _session(http, therapist, session_id)
            assert (session["state"], session["pending_action"]) == ("RUNNING", None)
            proxy.restore()
            connects = link.stats.connects
            assert _until(lambda: link.stats.connects > connects, EVENTUALLY_S)
            # The expired PAUSE is never replayed: the device walks on, and the session says so.
            assert (
                _until_simulated(device, lambda: not device.orthosis.applied_settings().walking, 2.0) is False
            )
            assert link.stats.commands_expired == 0 and link.stats.commands_failed == 0
            assert _session(http, therapist, session_id)["state"] == "RUNNING"
            assert http.post(f"{API}/sessions/{session_id}/stop", headers=therapist).status_code == 200
            assert _until_simulated(device, lambda: not device.orthosis.applied_settings().walking, 3.0)
        finally:
            link.close()
            bridge.stop()
            bridge.close()
