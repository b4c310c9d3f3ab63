"""uvicorn as ``cowalk serve`` and ``cowalk demo`` run it: half-sent requests are closed, big bodies cut.

A real server on 127.0.0.1 (ephemeral port) in a thread, spoken to over raw sockets.
"""

from __future__ import annotations

import select
import socket
import time
from collections.abc import Iterator

import pytest

from server.core.config import MIB, Settings
from server.main import create_app
from tests.server.server_helpers import served

HEADER_TIMEOUT_S = 0.5
"""Short, so the test is quick; the default is 10 s."""
CLOSE_BOUND_S = HEADER_TIMEOUT_S + 2.0
"""A liveness bound on seeing the close (the timer's slack on a busy machine), not a speed assertion."""


@pytest.fixture
def server_port(settings: Settings) -> Iterator[int]:
    settings = settings.model_copy(update={"header_timeout_s": HEADER_TIMEOUT_S})
    with served(create_app(settings), settings) as port:
        yield port


def _connect(port: int) -> socket.socket:
    connection = socket.create_connection(("127.0.0.1", port), timeout=CLOSE_BOUND_S + 5.0)
    return connection


def _read_until_closed(connection: socket.socket) -> bytes:
    received = b""
    while chunk := connection.recv(65536):
        received += chunk
    return received


def _read_answer(connection: socket.socket, ending: bytes) -> bytes:
    """What the server sent until ``ending`` arrived or it closed (a reset after the answer is fine)."""
    received = b""
    try:
        while ending not in received and (chunk := connection.recv(65536)):
            received += chunk
    except ConnectionResetError:
        pass
    return received


def test_a_half_sent_request_line_is_closed_after_the_header_timeout(server_port: int) -> None:
    with _connect(server_port) as connection:
        connection.sendall(b"GET /api/v1/users/me HT")
        sent_at = time.monotonic()
        assert _read_until_closed(connection) == b""
        waited_s = time.monotonic() - sent_at
    assert HEADER_TIMEOUT_S * 0.8 <= waited_s < CLOSE_BOUND_S


def test_a_connection_that_sends_nothing_is_closed_too(server_port: int) -> None:
    with _connect(server_port) as connection:
        opened_at = time.monotonic()
        assert _read_until_closed(connection) == b""
        assert time.monotonic() - opened_at < CLOSE_BOUND_S


def test_a_complete_request_is_answered_and_a_half_sent_second_one_is_closed(server_port: int) -> None:
    with _connect(server_port) as connection:
        connection.sendall(b"GET /api/v1/users/me HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")
        time.sleep(HEADER_TIMEOUT_S * 1.5)  # past the bound: the first request's headers were in time
        answer = connection.recv(65536)
        assert answer.startswith(b"HTTP/1.1 401 ")
        connection.sendall(b"GET /api/v1/users/me HTTP/1.1\r\nHost: 127")
        sent_at = time.monotonic()
        assert _read_until_closed(connection) == b""
        assert time.monotonic() - sent_at < CLOSE_BOUND_S


def test_a_chunked_body_without_content_length_is_cut_at_the_limit_with_413(server_port: int) -> None:
    head = (
        b"POST /api/v1/auth/login HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
        b"Transfer-Encoding: chunked\r\nConnection: close\r\n\r\n"
    )
    chunk = b" " * (64 * 1024)
    with _connect(server_port) as connection:
        connection.sendall(head)
        for _ in range(2 * MIB // len(chunk)):
            connection.sendall(b"%x\r\n%s\r\n" % (len(chunk), chunk))
            if select.select([connection], [], [], 0.05)[0]:  # answered: stop sending, read it
                break
        answer = _read_answer(connection, b"too large")
    assert answer.startswith(b"HTTP/1.1 413 ")
    assert b"request body too large" in answer
