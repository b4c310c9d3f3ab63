"""Re-keying a device (what ``cowalk demo`` does for its simulated device) and its link-state endpoint."""

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient
from sqlalchemy.orm import Session

from server.errors import NotAuthenticatedError, NotFoundError
from server.services.devices import authenticate_device, rekey_device
from tests.server.server_helpers import API, DeviceHandle, FakeClock, Headers


def test_a_new_key_replaces_the_old_one_at_once(db: Session, clock: FakeClock, device: DeviceHandle) -> None:
    old = device.headers["X-Device-Token"]
    new = rekey_device(db, clock, None, device.id)
    assert new != old
    assert authenticate_device(db, new).id == device.id
    with pytest.raises(NotAuthenticatedError):
        authenticate_device(db, old)
    with pytest.raises(NotFoundError):
        rekey_device(db, clock, None, 999)


def test_link_state_is_never_before_a_bridge_links_and_404_for_unknown_devices(
    app: FastAPI, client: TestClient, viewer_headers: Headers, device: DeviceHandle
) -> None:
    state = client.get(f"{API}/devices/{device.id}/link", headers=viewer_headers)
    assert state.status_code == 200
    assert state.json()["state"] == "never"
    assert state.json()["samples"] == 0
    assert client.get(f"{API}/devices/999/link", headers=viewer_headers).status_code == 404
    assert client.get(f"{API}/devices/{device.id}/link").status_code == 401
