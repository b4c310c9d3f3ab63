"""The Viser 3D view: the loopback scene, its poses from live and replayed samples, the login-guarded proxy.

No mocks: real Viser servers on 127.0.0.1 (every one stopped), the real app through its TestClient.
"""

from __future__ import annotations

import io
import math
import re
import socket
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import msgspec
import numpy as np
import pytest
from fastapi import FastAPI
from starlette.websockets import WebSocketDisconnect

from cowalk.simulator.orthosis import SimulatedOrthosis
from cowalk.simulator.telemetry import COLUMNS
from server.live.hub import SampleBlock, TelemetryHub
from server.recording.channels import REVIEW_DECIMATION, column_quantum
from server.recording.errors import UnreadableRecordingError
from server.recording.recorder import SessionInfo, SessionRecorder
from server.viewer3d.poses import ANKLE_HEIGHT_M, HIP_HALF_WIDTH_M
from server.viewer3d.recorded import NothingToReplayError, RecordedMotion, recorded_motion
from server.viewer3d.scene import UPDATE_RATE_HZ, OrthosisScene, Viewer3D
from tests.server.server_helpers import API, DeviceHandle, Headers, TestClient
from tests.server.test_server_recording_support import blocks, publish, simulated_samples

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
    _assert_pose_matches_within(scene, row, 1e-9)


def _assert_pose_matches_within(scene: OrthosisScene, row: dict[str, float], tolerance: float) -> None:
    torso = row["torso_angle_rad"]
    assert _pitch(scene.node("torso").wxyz) == pytest.approx(-torso, abs=tolerance)
    for leg, side in (("right", -1.0), ("left", 1.0)):
        thigh = torso + row[f"{leg}_hip_angle_rad"]
        shank = thigh - row[f"{leg}_knee_angle_rad"]
        # A segment drawn at absolute angle phi (forward positive) turns by -phi about +y (x fwd, z up).
        assert _pitch(scene.node(f"{leg}_thigh").wxyz) == pytest.approx(-thigh, abs=tolerance)
        assert _pitch(scene.node(f"{leg}_shank").wxyz) == pytest.approx(-shank, abs=tolerance)
        hip = np.asarray(scene.node(f"{leg}_thigh").position)
        knee = np.asarray(scene.node(f"{leg}_shank").position)
        assert hip[1] == pytest.approx(side * HIP_HALF_WIDTH_M)
        expected_knee = hip + LENGTH_M * np.array([math.sin(thigh), 0.0, -math.cos(thigh)])
        np.testing.assert_allclose(knee, expected_knee, atol=tolerance)
        assert _pitch(scene.node(f"{leg}_pulley_c").wxyz) == pytest.approx(-shank, abs=tolerance)
        pulley_a = torso + row[f"{leg}_pulley_a_angle_rad"]
        assert _pitch(scene.node(f"{leg}_pulley_a").wxyz) == pytest.approx(-pulley_a, abs=tolerance)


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


# --- replaying a recorded session -------------------------------------------------------------------

REPLAY_SAMPLES = 2_000
"""2 s at 1 kHz: 100 review samples, 1.98 s from the first to the last."""


def _record(path: Path, rows: np.ndarray) -> None:
    recorder = SessionRecorder(path.open("wb"), SessionInfo(1, 1, "P-1", "CW2-1"), fsync=False)
    recorder.start()
    for block in blocks(rows, 100):
        recorder.on_samples(1, block)
    recorder.close()


def _assert_review_rows(motion: RecordedMotion, rows: np.ndarray) -> None:
    """Each replayed row is the recorded 20th sample, every column within half its recorded quantum."""
    picked = rows[::REVIEW_DECIMATION][: motion.frames]
    assert set(motion.samples.columns) == set(COLUMNS)
    for name in COLUMNS:
        replayed = motion.samples.column(name)
        expected = picked[:, COLUMNS.index(name)]
        assert np.allclose(replayed, expected, rtol=0.0, atol=0.5 * column_quantum(name) + 1e-12), name


def test_a_recordings_motion_is_its_50_hz_review_samples_on_the_recorded_clock(tmp_path: Path) -> None:
    rows = simulated_samples(REPLAY_SAMPLES)
    _record(tmp_path / "s.mcap", rows)
    with (tmp_path / "s.mcap").open("rb") as stream:
        motion = recorded_motion(stream)
    assert motion.frames == REPLAY_SAMPLES // REVIEW_DECIMATION == 100
    _assert_review_rows(motion, rows)
    np.testing.assert_allclose(motion.offsets_s, np.arange(100) * 0.02, atol=1e-9)
    assert motion.duration_s == pytest.approx(1.98)


def test_a_recording_cut_short_replays_what_it_holds(tmp_path: Path) -> None:
    rows = simulated_samples(REPLAY_SAMPLES)
    path = tmp_path / "s.mcap"
    _record(path, rows)
    data = path.read_bytes()
    with io.BytesIO(data[: int(len(data) * 0.6)]) as cut:  # no footer, the last chunk cut
        motion = recorded_motion(cut)
    assert 0 < motion.frames < 100
    _assert_review_rows(motion, rows)


def test_a_recording_without_samples_or_not_mcap_is_refused_with_its_reason(tmp_path: Path) -> None:
    _record(tmp_path / "empty.mcap", simulated_samples(REPLAY_SAMPLES)[:0])
    with (tmp_path / "empty.mcap").open("rb") as stream, pytest.raises(NothingToReplayError):
        recorded_motion(stream)
    with pytest.raises(UnreadableRecordingError, match="cannot be read"):
        recorded_motion(io.BytesIO(b"this is not an MCAP file at all"))


def _replay(client: TestClient, headers: Headers, session_id: int) -> httpx.Response:
    return client.post(f"{VIEWER}/replay", json={"session_id": session_id}, headers=headers)


def test_replay_plays_a_stopped_sessions_recording_at_its_pace_and_refuses_while_it_runs(
    client: TestClient,
    app: FastAPI,
    viewer_headers: Headers,
    therapist_headers: Headers,
    device: DeviceHandle,
    running_session_id: int,
) -> None:
    rows = simulated_samples(REPLAY_SAMPLES)
    publish(app.state.hub, device.id, rows)
    assert app.state.recordings.wait_idle(running_session_id)
    running = _replay(client, viewer_headers, running_session_id)
    assert running.status_code == 409 and "RUNNING" in running.text
    paused = client.post(f"{API}/sessions/{running_session_id}/pause", headers=therapist_headers)
    assert paused.status_code == 200, paused.text
    assert _replay(client, viewer_headers, running_session_id).status_code == 409  # still recorded
    assert app.state.viewer3d.started is None  # nothing was started for a refused replay

    stopped = client.post(f"{API}/sessions/{running_session_id}/stop", headers=therapist_headers)
    assert stopped.status_code == 200
    start = time.monotonic()
    answered = _replay(client, viewer_headers, running_session_id)
    assert answered.status_code == 200, answered.text
    assert answered.json() == {"session_id": running_session_id, "frames": 100, "duration_s": 1.98}
    replay = app.state.viewer3d.replaying
    assert replay is not None and replay.session_id == running_session_id
    assert replay.done.wait(timeout=replay.duration_s + 30.0)
    assert time.monotonic() - start >= replay.duration_s  # paced by the recording, not pushed at once
    viewer: Viewer3D = app.state.viewer3d
    scene = viewer.started
    assert scene is not None
    _wait_for_push(scene, scene.pushes - 1)
    last = rows[(100 - 1) * REVIEW_DECIMATION]
    assert abs(last[COLUMNS.index("right_knee_angle_rad")]) > 0.01  # a pose the still scene does not show
    _assert_pose_matches_within(scene, dict(zip(COLUMNS, last.tolist(), strict=True)), 1e-5)


def test_replay_needs_a_login_the_same_origin_and_a_recording(
    client: TestClient, viewer_headers: Headers, session_id: int
) -> None:
    assert client.post(f"{VIEWER}/replay", json={"session_id": session_id}).status_code == 401
    foreign = {**viewer_headers, "Origin": "https://evil.example"}
    assert _replay(client, foreign, session_id).status_code == 403
    assert _replay(client, viewer_headers, 999).status_code == 404
    never_started = _replay(client, viewer_headers, session_id)  # CREATED: no recording
    assert never_started.status_code == 404 and "recording" in never_started.text
    bad = client.post(f"{VIEWER}/replay", json={"session_id": 0}, headers=viewer_headers)
    assert bad.status_code == 422


def test_replay_recovers_a_recording_cut_short_by_a_crash_first(
    client: TestClient,
    app: FastAPI,
    viewer_headers: Headers,
    therapist_headers: Headers,
    device: DeviceHandle,
    running_session_id: int,
) -> None:
    publish(app.state.hub, device.id, simulated_samples(REPLAY_SAMPLES))
    assert (
        client.post(f"{API}/sessions/{running_session_id}/stop", headers=therapist_headers).status_code == 200
    )
    store = app.state.recordings.store
    path = store.path_of(running_session_id)
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * 0.6)])  # as a killed server leaves it: no summary, no footer
    assert not store.is_complete(running_session_id)
    answered = _replay(client, viewer_headers, running_session_id)
    assert answered.status_code == 200, answered.text
    assert 0 < answered.json()["frames"] < 100
    assert store.is_complete(running_session_id)  # recovered in place, as the export would
    app.state.viewer3d.replaying.done.wait(timeout=30.0)


def test_the_logo_visers_page_fetches_from_the_site_root_is_served(client: TestClient) -> None:
    logo = client.get("/logo.svg")
    assert logo.status_code == 200
    assert logo.headers["content-type"].startswith("image/svg+xml")
    assert b"<svg" in logo.content
