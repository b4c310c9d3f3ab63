"""The Viser 3D view: the loopback scene, its poses from live and replayed samples, the login-guarded proxy.

No mocks: real Viser servers on 127.0.0.1 (every one stopped), the real app through its TestClient.
"""

from __future__ import annotations

import math
import re
import socket
import time
from collections.abc import Iterator

import httpx
import msgspec
import numpy as np
import pytest
from fastapi import FastAPI
from starlette.websockets import WebSocketDisconnect

from cowalk.simulator.orthosis import SimulatedOrthosis
from cowalk.simulator.telemetry import COLUMNS
from server.live.hub import SampleBlock, TelemetryHub
from server.viewer3d.poses import ANKLE_HEIGHT_M, HIP_HALF_WIDTH_M
from server.viewer3d.scene import UPDATE_RATE_HZ, OrthosisScene
from tests.server.server_helpers import API, DeviceHandle, Headers, TestClient

LENGTH_M = 0.4
VIEWER = f"{API}/viewer3d"


@pytest.fixture(scope="module")
def simulated() -> SampleBlock:
    return SampleBlock(COLUMNS, np.asarray(SimulatedOrthosis().run(100).samples, dtype=np.float64))


@pytest.fixture
def scene() -> Iterator[OrthosisScene]:
    running = OrthosisScene(TelemetryHub())
    try:
        yield running
    finally:
        running.close()


def _pitch(wxyz: np.ndarray) -> float:
    """The rotation angle about +y of a quaternion that turns about y only (checked)."""
    w, x, y, z = (float(v) for v in wxyz)
    assert abs(x) < 1e-9 and abs(z) < 1e-9
    return 2.0 * math.atan2(y, w)


def _wait_for_push(scene: OrthosisScene, pushes: int, timeout_s: float = 2.0) -> None:
    deadline = time.monotonic() + timeout_s
    while scene.pushes <= pushes:
        assert time.monotonic() < deadline, "the scene did not update"
        time.sleep(0.005)


def _assert_pose_matches(scene: OrthosisScene, row: dict[str, float]) -> None:
    torso = row["torso_angle_rad"]
    assert _pitch(scene.node("torso").wxyz) == pytest.approx(-torso, abs=1e-9)
    for leg, side in (("right", -1.0), ("left", 1.0)):
        thigh = torso + row[f"{leg}_hip_angle_rad"]
        shank = thigh - row[f"{leg}_knee_angle_rad"]
        # A segment drawn at absolute angle phi (forward positive) turns by -phi about +y (x fwd, z up).
        assert _pitch(scene.node(f"{leg}_thigh").wxyz) == pytest.approx(-thigh, abs=1e-9)
        assert _pitch(scene.node(f"{leg}_shank").wxyz) == pytest.approx(-shank, abs=1e-9)
        hip = np.asarray(scene.node(f"{leg}_thigh").position)
        knee = np.asarray(scene.node(f"{leg}_shank").position)
        assert hip[1] == pytest.approx(side * HIP_HALF_WIDTH_M)
        expected_knee = hip + LENGTH_M * np.array([math.sin(thigh), 0.0, -math.cos(thigh)])
        np.testing.assert_allclose(knee, expected_knee, atol=1e-9)
        assert _pitch(scene.node(f"{leg}_pulley_c").wxyz) == pytest.approx(-shank, abs=1e-9)
        pulley_a = torso + row[f"{leg}_pulley_a_angle_rad"]
        assert _pitch(scene.node(f"{leg}_pulley_a").wxyz) == pytest.approx(-pulley_a, abs=1e-9)


def _row(block: SampleBlock, i: int = -1) -> dict[str, float]:
    return dict(zip(block.columns, block.rows[i].tolist(), strict=True))


def test_the_scene_serves_on_loopback_and_reports_the_port_viser_actually_took() -> None:
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        taken = busy.getsockname()[1]
        scene = OrthosisScene(TelemetryHub(), port=taken)
        try:
            assert scene.port != taken and scene.port > 0
            assert httpx.get(f"http://127.0.0.1:{scene.port}/", timeout=5.0).status_code == 200
        finally:
            scene.close()
    with pytest.raises(httpx.TransportError):
        httpx.get(f"http://127.0.0.1:{scene.port}/", timeout=2.0)


def test_live_samples_of_the_followed_device_move_thighs_and_shanks_by_their_angles(
    scene: OrthosisScene, simulated: SampleBlock
) -> None:
    hub = scene.hub
    scene.follow(7)
    before = scene.pushes
    hub.publish_samples(7, simulated)
    _wait_for_push(scene, before)
    row = _row(simulated)
    assert abs(row["right_knee_angle_rad"]) > 0.01  # the check below means something
    _assert_pose_matches(scene, row)
    ankles_z = [
        scene.node(f"{leg}_shank").position[2] - LENGTH_M * math.cos(-_pitch(scene.node(f"{leg}_shank").wxyz))
        for leg in ("right", "left")
    ]
    assert min(ankles_z) == pytest.approx(ANKLE_HEIGHT_M)  # the lower ankle stands at ankle height
    shank_before = np.asarray(scene.node("right_shank").wxyz).copy()

    other = SampleBlock(COLUMNS, simulated.rows[:1].copy())
    other.rows[0, other.index["right_knee_angle_rad"]] += 0.5
    pushes = scene.pushes
    hub.publish_samples(8, other)  # not the followed device
    time.sleep(3.0 / UPDATE_RATE_HZ)
    assert scene.pushes == pushes
    np.testing.assert_array_equal(scene.node("right_shank").wxyz, shank_before)


def test_the_scene_pushes_at_most_30_updates_a_second(scene: OrthosisScene, simulated: SampleBlock) -> None:
    hub = scene.hub
    scene.follow(1)
    start, pushes = time.monotonic(), scene.pushes
    while time.monotonic() - start < 0.5 or (scene.pushes - pushes < 3 and time.monotonic() - start < 30.0):
        for i in range(0, 100, 5):
            hub.publish_samples(1, SampleBlock(COLUMNS, simulated.rows[i : i + 5]))
        time.sleep(0.001)
    elapsed_s = time.monotonic() - start
    time.sleep(0.05)
    assert 3 <= scene.pushes - pushes <= elapsed_s * UPDATE_RATE_HZ + 2


def test_a_replay_plays_the_recording_at_its_recorded_pace(
    scene: OrthosisScene, simulated: SampleBlock
) -> None:
    duration_s = float(simulated.column("time_s")[-1] - simulated.column("time_s")[0])
    start = time.monotonic()
    done = scene.replay(simulated)
    assert done.wait(timeout=duration_s + 30.0)
    elapsed_s = time.monotonic() - start
    assert elapsed_s >= duration_s  # paced by the recorded clock, not pushed out at once
    _wait_for_push(scene, scene.pushes - 1)
    _assert_pose_matches(scene, _row(simulated))


def test_the_client_page_needs_a_login(client: TestClient, viewer_headers: Headers, app: FastAPI) -> None:
    assert client.get(f"{VIEWER}/").status_code == 401
    assert client.get(f"{VIEWER}/", headers={"Authorization": "Bearer not-a-token"}).status_code == 401
    page = client.get(f"{VIEWER}/", headers=viewer_headers)
    assert page.status_code == 200
    assert page.headers["content-type"].startswith("text/html")
    assert "googletagmanager" not in page.text
    script = re.search(r'src="\./(assets/[^"]+\.js)"', page.text)
    assert script is not None
    asset = client.get(f"{VIEWER}/{script.group(1)}", headers=viewer_headers)
    assert asset.status_code == 200 and asset.headers["content-type"] == "application/javascript"
    assert client.get(f"{VIEWER}/{script.group(1)}").status_code == 401
    assert client.get(f"{VIEWER}/%2E%2E/%2E%2E/__init__.py", headers=viewer_headers).status_code == 404
    foreign = {**viewer_headers, "Origin": "https://evil.example"}
    assert client.get(f"{VIEWER}/", headers=foreign).status_code == 403
    assert app.state.viewer3d.started is not None  # the page started the scene


def test_the_viser_websocket_refuses_a_foreign_origin_and_a_missing_login(
    client: TestClient, viewer_headers: Headers
) -> None:
    for headers in ({**viewer_headers, "Origin": "https://evil.example"}, {"Origin": "http://testserver"}):
        with pytest.raises(WebSocketDisconnect) as refused, client.websocket_connect(VIEWER, headers=headers):
            pass
        assert refused.value.code == 1008


def test_the_viser_websocket_is_relayed_for_a_logged_in_same_origin_browser(
    client: TestClient, viewer_headers: Headers, app: FastAPI
) -> None:
    token = viewer_headers["Authorization"].removeprefix("Bearer ")
    headers = {"Origin": "http://testserver", "Cookie": f"cowalk_session={token}"}
    names: set[str] = set()
    with client.websocket_connect(VIEWER, headers=headers, subprotocols=["viser-v0.2.23"]) as ws:
        # viser 0.2.x picks no subprotocol; the relay accepts whatever Viser picked (newer: viser-v<version>).
        assert ws.accepted_subprotocol is None
        for _ in range(50):
            window = msgspec.msgpack.decode(ws.receive_bytes())  # Viser's msgpack window of messages
            names |= {str(message.get("name")) for message in window}
            if "/right_shank" in names:
                break
    assert {"/torso", "/right_thigh", "/right_shank", "/left_pulley_c", "/left_belts"} <= names
    assert app.state.viewer3d.started is not None


def test_follow_selects_the_sessions_device(
    client: TestClient,
    viewer_headers: Headers,
    session_id: int,
    device: DeviceHandle,
    app: FastAPI,
) -> None:
    assert client.post(f"{VIEWER}/follow", json={"session_id": session_id}).status_code == 401
    missing = client.post(f"{VIEWER}/follow", json={"session_id": 999}, headers=viewer_headers)
    assert missing.status_code == 404
    followed = client.post(f"{VIEWER}/follow", json={"session_id": session_id}, headers=viewer_headers)
    assert followed.status_code == 200, followed.text
    assert followed.json() == {"session_id": session_id, "device_id": device.id}
    assert app.state.viewer3d.started is None  # following alone does not start Viser
    assert client.get(f"{VIEWER}/", headers=viewer_headers).status_code == 200
    assert app.state.viewer3d.started.device_id == device.id
