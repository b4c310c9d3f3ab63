"""Fixtures: a real app on a real SQLite file in tmp_path, a movable clock, users of every role."""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi import FastAPI
from sqlalchemy.orm import Session

from server.core.config import Settings
from server.db.models import Role
from server.main import create_app
from tests.server.server_helpers import (
    API,
    PATIENT,
    DeviceHandle,
    FakeClock,
    Headers,
    TestClient,
    make_user,
    new_session,
    register_device,
    start_running,
    token_headers,
)


@pytest.fixture
def clock() -> FakeClock:
    return FakeClock()


@pytest.fixture(scope="session")
def migrated_database(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A database file migrated to head once per test run; each test gets a copy."""
    data_dir = tmp_path_factory.mktemp("template")
    create_app(Settings(data_dir=data_dir)).state.engine.dispose()
    return data_dir / "cowalk.db"


@pytest.fixture
def settings(tmp_path: Path, migrated_database: Path) -> Settings:
    shutil.copyfile(migrated_database, tmp_path / "cowalk.db")
    return Settings(data_dir=tmp_path)


@pytest.fixture
def app(settings: Settings, clock: FakeClock) -> FastAPI:
    return create_app(settings, clock=clock)


@pytest.fixture
def client(app: FastAPI) -> Iterator[TestClient]:
    with TestClient(app) as test_client:
        yield test_client


@pytest.fixture
def db(app: FastAPI) -> Iterator[Session]:
    session: Session = app.state.session_factory()
    yield session
    session.close()


@pytest.fixture
def admin_headers(app: FastAPI, client: TestClient, clock: FakeClock) -> Headers:
    make_user(app, clock, "admin", Role.ADMIN)
    return token_headers(app, clock, "admin")


@pytest.fixture
def therapist_headers(app: FastAPI, client: TestClient, clock: FakeClock) -> Headers:
    make_user(app, clock, "therapist", Role.THERAPIST)
    return token_headers(app, clock, "therapist")


@pytest.fixture
def therapist2_headers(app: FastAPI, client: TestClient, clock: FakeClock) -> Headers:
    make_user(app, clock, "therapist2", Role.THERAPIST)
    return token_headers(app, clock, "therapist2")


@pytest.fixture
def viewer_headers(app: FastAPI, client: TestClient, clock: FakeClock) -> Headers:
    make_user(app, clock, "viewer", Role.VIEWER)
    return token_headers(app, clock, "viewer")


@pytest.fixture
def device(client: TestClient, admin_headers: Headers) -> DeviceHandle:
    return register_device(client, admin_headers)


@pytest.fixture
def patient_id(client: TestClient, therapist_headers: Headers) -> int:
    response = client.post(f"{API}/patients", json=PATIENT, headers=therapist_headers)
    assert response.status_code == 201, response.text
    return int(response.json()["id"])


@pytest.fixture
def session_id(client: TestClient, therapist_headers: Headers, patient_id: int, device: DeviceHandle) -> int:
    """A CREATED session: assistance 50 % / 50 %, 2.0 km/h."""
    return new_session(
        client,
        therapist_headers,
        patient_id,
        device.id,
        assistance_left_pct=50.0,
        assistance_right_pct=50.0,
        gait_speed_km_h=2.0,
    )


@pytest.fixture
def running_session_id(app: FastAPI, client: TestClient, therapist_headers: Headers, session_id: int) -> int:
    """A RUNNING session: started, and the device has answered that it walks."""
    start_running(client, therapist_headers, app, session_id)
    return session_id
