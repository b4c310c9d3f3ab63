"""Error answers: one body shape per status, and an unexpected error is a logged JSON 500."""

from __future__ import annotations

import pytest
from fastapi import FastAPI

from tests.server.server_helpers import API, Headers, TestClient


def test_an_unexpected_error_is_a_logged_json_500(app: FastAPI, caplog: pytest.LogCaptureFixture) -> None:
    def explode() -> None:
        raise RuntimeError("boom")

    app.add_api_route("/explode", explode)
    with TestClient(app, raise_server_exceptions=False) as client:
        response = client.get("/explode")
    assert response.status_code == 500
    assert response.json() == {"detail": "internal server error; it has been logged"}
    assert "unexpected error on GET /explode" in caplog.text


def test_401_asks_for_a_bearer_token(client: TestClient) -> None:
    response = client.get(f"{API}/patients")
    assert response.status_code == 401
    assert response.headers["WWW-Authenticate"] == "Bearer"
    assert "Authorization: Bearer" in response.json()["detail"]


def test_a_malformed_body_is_422_with_the_location(client: TestClient, therapist_headers: Headers) -> None:
    response = client.post(f"{API}/patients", json={"height_m": "tall"}, headers=therapist_headers)
    assert response.status_code == 422
    fields = {tuple(item["loc"]) for item in response.json()["detail"]}
    assert ("body", "height_m") in fields and ("body", "body_mass_kg") in fields


def test_ids_beyond_32_bits_are_422_not_500(client: TestClient, viewer_headers: Headers) -> None:
    response = client.get(f"{API}/sessions/{2**63}", headers=viewer_headers)
    assert response.status_code == 422
    assert response.json()["detail"][0]["bound"] == {"le": 2**31 - 1}


def test_the_openapi_document_and_docs_are_served(client: TestClient) -> None:
    assert client.get("/docs").status_code == 200
    document = client.get("/openapi.json").json()
    assert all(path.startswith(API) for path in document["paths"])
    settings = document["paths"][f"{API}/sessions/{{session_id}}/settings"]["put"]["responses"]
    assert {"202", "401", "403", "404", "409", "422"} <= set(settings)
