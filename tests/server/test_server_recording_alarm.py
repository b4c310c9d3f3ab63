"""A recorder that cannot keep up raises a stored server alarm (DESIGN §7), without blocking the link."""

from __future__ import annotations

import time
from pathlib import Path
from typing import BinaryIO

from fastapi import FastAPI
from fastapi.testclient import TestClient

from server.recording.service import RECORDER_TROUBLE_ALARM_CODE, RecordingService
from server.recording.store import LocalRecordingStore
from tests.server.server_helpers import API, DeviceHandle, Headers
from tests.server.test_server_recording import HungDisk
from tests.server.test_server_recording_support import publish_returns, simulated_samples


class StallingStore(LocalRecordingStore):
    """A local store whose disk stops answering once ``disk.stalled`` is set."""

    def __init__(self, root: Path) -> None:
        super().__init__(root)
        self.disk: HungDisk | None = None

    def open_for_write(self, session_id: int) -> BinaryIO:
        self.root.mkdir(parents=True, exist_ok=True)
        self.disk = HungDisk(self.path_of(session_id))
        return self.disk  # type: ignore[return-value]


def test_dropped_samples_become_a_recorder_trouble_alarm_on_the_session(
    app: FastAPI,
    client: TestClient,
    therapist_headers: Headers,
    session_id: int,
    device: DeviceHandle,
    tmp_path: Path,
) -> None:
    store = StallingStore(tmp_path / "stalling")
    app.state.recordings = RecordingService(
        app.state.hub,
        store,
        tmp_path / "reports",
        session_factory=app.state.session_factory,
        max_queue_items=4,
        fsync=False,
    )
    assert client.post(f"{API}/sessions/{session_id}/start", headers=therapist_headers).status_code == 200
    assert store.disk is not None
    store.disk.stalled.set()
    # the publisher never waits for the disk
    assert publish_returns(app.state.hub, device.id, simulated_samples(4000), 20)

    def trouble_alarms() -> list[dict[str, object]]:
        listed = client.get(f"{API}/alarms", params={"session_id": session_id}, headers=therapist_headers)
        return [a for a in listed.json()["data"] if a["code"] == RECORDER_TROUBLE_ALARM_CODE]

    deadline = time.monotonic() + 5.0
    while not trouble_alarms() and time.monotonic() < deadline:
        time.sleep(0.05)
    store.disk.released.set()
    alarms = trouble_alarms()
    assert alarms, "no recorder-trouble alarm was stored"
    assert "not recorded" in str(alarms[0]["text"])
    app.state.recordings.stop(session_id)
