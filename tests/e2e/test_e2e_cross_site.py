"""A page on another loopback port (same site: SameSite=Strict sends the cookie) cannot act as the therapist.

Small on purpose: the server alone (no simulated device), one browser context, two pages.
"""

from __future__ import annotations

import http.server
import logging
import threading
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from playwright.sync_api import Browser

from server.core.clock import utc_now
from server.core.config import Settings
from server.db.models import Role
from server.main import create_app
from tests.server.server_helpers import API, PASSWORD, PATIENT, make_user, served, token_headers

pytestmark = pytest.mark.e2e

ATTACK_PAGE = """<!doctype html><title>cat pictures</title>
<script>
  fetch("{target}", {{method: "POST", credentials: "include", mode: "no-cors"}})
    .then(() => {{ document.title = "sent"; }}, () => {{ document.title = "sent"; }});
</script>"""
"""What a page on any other port of the host can do: a credentialed POST without a body (STOP, here)."""


class _AttackPage(http.server.BaseHTTPRequestHandler):
    page = b""

    def do_GET(self) -> None:
        self.send_response(200)
        self.send_header("Content-Type", "text/html")
        self.end_headers()
        self.wfile.write(self.page)

    def log_message(self, format: str, *args: object) -> None:
        pass


@pytest.fixture
def attack_server() -> Iterator[http.server.HTTPServer]:
    server = http.server.HTTPServer(("127.0.0.1", 0), _AttackPage)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield server
    finally:
        server.shutdown()
        server.server_close()
        thread.join(timeout=5.0)


@pytest.fixture
def cowalk(tmp_path: Path) -> Iterator[tuple[str, dict[str, str], int]]:
    """The server on an ephemeral port with a CREATED session: ``(base URL, admin headers, session id)``."""
    settings = Settings(data_dir=tmp_path)
    app = create_app(settings)
    make_user(app, utc_now, "admin", Role.ADMIN)
    make_user(app, utc_now, "therapist", Role.THERAPIST)
    headers = token_headers(app, utc_now, "admin")
    with served(app, settings) as port:
        base = f"http://127.0.0.1:{port}"
        with httpx.Client(base_url=f"{base}{API}", headers=headers, timeout=10.0) as api:
            device = api.post("/devices", json={"name": "Ward 3", "serial": "CW2-0001"}).json()
            patient = api.post("/patients", json=PATIENT).json()
            session = api.post("/sessions", json={"patient_id": patient["id"], "device_id": device["id"]})
            assert session.status_code == 201, session.text
        yield base, headers, int(session.json()["id"])


def _state(base: str, headers: dict[str, str], session_id: int) -> str:
    answer = httpx.get(f"{base}{API}/sessions/{session_id}", headers=headers, timeout=10.0)
    return str(answer.json()["state"])


def test_a_page_on_another_loopback_port_cannot_stop_a_session_with_the_cookie_but_the_dashboard_can(
    browser: Browser,
    attack_server: http.server.HTTPServer,
    cowalk: tuple[str, dict[str, str], int],
    caplog: pytest.LogCaptureFixture,
) -> None:
    base, headers, session_id = cowalk
    target = f"{base}{API}/sessions/{session_id}/stop"
    attacker = f"http://127.0.0.1:{attack_server.server_address[1]}"
    _AttackPage.page = ATTACK_PAGE.format(target=target).encode()
    context = browser.new_context()
    try:
        signed_in = context.request.post(
            f"{base}{API}/auth/login", data={"username": "therapist", "password": PASSWORD}
        )
        assert signed_in.ok, signed_in.text()
        page = context.new_page()
        with caplog.at_level(logging.WARNING, logger="server.api.csrf"):
            page.goto(f"{attacker}/")
            page.wait_for_function("document.title === 'sent'")
        assert _state(base, headers, session_id) == "CREATED"
        refusals = [record.getMessage() for record in caplog.records if record.name == "server.api.csrf"]
        assert len(refusals) == 1
        # The browser did send the cookie (same site): the Origin check is what refused it.
        assert "with the session cookie" in refusals[0] and repr(attacker) in refusals[0]

        page.goto(f"{base}/")  # the dashboard's own origin: STOP is always reachable
        status = page.evaluate(f"fetch({target!r}, {{method: 'POST'}}).then(answer => answer.status)")
        assert status == 200
        assert _state(base, headers, session_id) == "STOPPED"
    finally:
        context.close()
