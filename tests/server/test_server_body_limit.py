"""The request-body limit: 413 before parsing, for declared and for streamed bodies."""

from __future__ import annotations

from collections.abc import Iterator

from server.core.config import MIB, Settings
from server.main import create_app
from tests.server.server_helpers import API, FakeClock, TestClient

JSON = {"Content-Type": "application/json"}

TEN_MIB = 10 * MIB


def _chunks(total_bytes: int, chunk_bytes: int = 64 * 1024) -> Iterator[bytes]:
    sent = 0
    while sent < total_bytes:
        yield b" " * min(chunk_bytes, total_bytes - sent)
        sent += chunk_bytes


def test_a_10_mib_anonymous_body_is_refused_with_413_before_it_is_parsed(client: TestClient) -> None:
    body = b'{"username": "x", "password": "' + b"a" * TEN_MIB + b'"}'
    response = client.post(f"{API}/auth/login", content=body, headers=JSON)
    assert response.status_code == 413
    assert response.json()["detail"] == f"request body too large: at most {MIB} bytes are accepted"


def test_a_streamed_body_without_content_length_is_cut_at_the_limit(client: TestClient) -> None:
    response = client.post(f"{API}/auth/login", content=_chunks(2 * MIB), headers=JSON)
    assert response.status_code == 413
    assert "too large" in response.json()["detail"]


def test_a_body_under_the_limit_is_parsed_as_before(client: TestClient) -> None:
    body = b'{"username": "nobody", "password": "' + b"a" * 1000 + b'"}' + b" " * (MIB - 2000)
    response = client.post(f"{API}/auth/login", content=body, headers=JSON)
    assert response.status_code == 401


def test_the_limit_is_configurable(settings: Settings, clock: FakeClock) -> None:
    small = create_app(settings.model_copy(update={"max_request_body_bytes": 4096}), clock=clock)
    body = b'{"username": "nobody", "password": "' + b"a" * 5000 + b'"}'
    with TestClient(small) as client:
        response = client.post(f"{API}/auth/login", content=body, headers=JSON)
    assert response.status_code == 413
    assert "at most 4096 bytes" in response.json()["detail"]
