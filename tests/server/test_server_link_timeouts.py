"""The device link's keep-alive and lost timeout come from ``Settings`` (``COWALK_LINK_*``), validated."""

from __future__ import annotations

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient
from pydantic import ValidationError

from cowalk.wire import PROTOCOL_VERSION
from server.core.config import Settings
from server.device_link.supervisor import LinkState, LinkSupervisor
from tests.server.server_helpers import API, DeviceHandle, Headers
from tests.server.test_server_device_link import Collector, ManualClock, _until

LINK = f"{API}/devices/link"
KEEPALIVE_S = 0.2
LOST_TIMEOUT_S = 0.5


@pytest.fixture
def settings(settings: Settings, monkeypatch: pytest.MonkeyPatch) -> Settings:
    """The shared settings, with a shorter keep-alive and lost timeout set the way a clinic sets them."""
    monkeypatch.setenv("COWALK_LINK_KEEPALIVE_S", str(KEEPALIVE_S))
    monkeypatch.setenv("COWALK_LINK_LOST_TIMEOUT_S", str(LOST_TIMEOUT_S))
    return Settings(data_dir=settings.data_dir)


def _hello(client: TestClient, device: DeviceHandle) -> dict[str, object]:
    """Opens a link, says hello, returns the welcome and closes the link (the device then goes silent)."""
    with client.websocket_connect(LINK, headers=device.headers) as ws:
        ws.send_json(
            {
                "type": "hello",
                "protocol_version": PROTOCOL_VERSION,
                "serial": "CW2-0001",
                "columns": ["time_s"],
                "rate_hz": 1000.0,
            }
        )
        welcome: dict[str, object] = ws.receive_json()
    return welcome


def test_the_configured_timeouts_reach_the_supervisor_and_the_bridges_welcome(
    app: FastAPI, client: TestClient, device: DeviceHandle
) -> None:
    supervisor: LinkSupervisor = app.state.device_links
    assert (supervisor.keepalive_s, supervisor.lost_timeout_s) == (KEEPALIVE_S, LOST_TIMEOUT_S)
    assert supervisor.watchdog_period_s == pytest.approx(LOST_TIMEOUT_S / 10)
    welcome = _hello(client, device)
    assert welcome["type"] == "welcome"
    assert (welcome["keepalive_s"], welcome["lost_timeout_s"]) == (KEEPALIVE_S, LOST_TIMEOUT_S)


def test_a_silent_device_is_lost_after_the_configured_timeout_not_the_default(
    app: FastAPI, client: TestClient, device: DeviceHandle, therapist_headers: Headers
) -> None:
    supervisor: LinkSupervisor = app.state.device_links
    monotonic = ManualClock()
    supervisor.monotonic = monotonic  # the supervisor create_app built from the settings, on a clock we move
    collector = Collector()
    app.state.hub.subscribe(collector, device.id)
    _hello(client, device)
    assert _until(lambda: supervisor.state(device.id) is LinkState.DISCONNECTED)
    monotonic.now_s += LOST_TIMEOUT_S - 0.05
    assert supervisor.check() == []
    assert supervisor.state(device.id) is LinkState.DISCONNECTED
    monotonic.now_s += 0.1  # 0.55 s of silence: past the configured 0.5 s, far from the default 3 s
    assert _until(lambda: supervisor.state(device.id) is LinkState.LOST)

    def lost_events() -> list[dict[str, object]]:
        return [event for event in collector.of_type("link") if event["state"] == "lost"]

    assert _until(lambda: bool(lost_events()))  # the watchdog stores the alarm, then publishes
    [lost] = lost_events()
    assert lost["silent_s"] == pytest.approx(LOST_TIMEOUT_S + 0.05, abs=1e-6)
    alarms = client.get(f"{API}/alarms", params={"device_id": device.id}, headers=therapist_headers).json()
    assert [alarm["id"] for alarm in alarms["data"]] == [lost["alarm_id"]]
    assert alarms["data"][0]["text"].startswith("Device link silent")


def test_a_lost_timeout_not_longer_than_the_keepalive_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(ValidationError, match="must be longer than link_keepalive_s"):
        Settings(link_keepalive_s=3.0, link_lost_timeout_s=3.0)
    monkeypatch.setenv("COWALK_LINK_KEEPALIVE_S", "5")
    with pytest.raises(ValidationError, match=r"link_lost_timeout_s \(3 s\) must be longer"):
        Settings()  # the default 3 s lost timeout against a 5 s keep-alive
    monkeypatch.setenv("COWALK_LINK_KEEPALIVE_S", "0")
    with pytest.raises(ValidationError, match="greater than 0"):
        Settings()
    monkeypatch.delenv("COWALK_LINK_KEEPALIVE_S")
    assert (Settings().link_keepalive_s, Settings().link_lost_timeout_s) == (1.0, 3.0)


def test_the_supervisor_refuses_inconsistent_timeouts(app: FastAPI) -> None:
    state = app.state
    for keepalive_s, lost_timeout_s in ((1.0, 1.0), (2.0, 1.0), (0.0, 1.0)):
        with pytest.raises(ValueError, match="keepalive_s < lost_timeout_s"):
            LinkSupervisor(
                state.hub,
                state.session_factory,
                state.clock,
                keepalive_s=keepalive_s,
                lost_timeout_s=lost_timeout_s,
            )
