"""How uvicorn serves the app (``cowalk serve``, ``cowalk demo``): its config, and a header timeout.

uvicorn bounds the idle time between two requests of a keep-alive connection (``timeout_keep_alive``) but
not the time a client may take to send a request's headers: a client that sends half a request line and
then nothing holds its connection (and its file descriptor) for good, and enough of them exhaust the server
(slowloris). ``HeaderTimeoutProtocol`` closes a connection whose request headers are not complete
``header_timeout_s`` after it opened, or after the first byte of a later request on the same connection.
"""

from __future__ import annotations

import asyncio
import logging
from typing import Any

import uvicorn
from fastapi import FastAPI
from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

from server.core.config import HEADER_TIMEOUT_S, Settings

logger = logging.getLogger(__name__)


class HeaderTimeoutProtocol(HttpToolsProtocol):
    """uvicorn's httptools protocol, closing connections whose request headers take too long."""

    header_timeout_s: float = HEADER_TIMEOUT_S
    """Set per server by ``with_header_timeout``."""

    _header_timer: asyncio.TimerHandle | None = None

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        """Arm the header timer as the connection opens."""
        super().connection_made(transport)
        self._arm_header_timer()

    def on_message_begin(self) -> None:
        """A request's first byte: on a reused connection its headers get the same bound."""
        super().on_message_begin()
        if self._header_timer is None:
            self._arm_header_timer()

    def on_headers_complete(self) -> None:
        """The headers are in: the body and the answer are the app's business."""
        self._cancel_header_timer()
        super().on_headers_complete()

    def connection_lost(self, exc: Exception | None) -> None:
        """Drop the timer with the connection."""
        self._cancel_header_timer()
        super().connection_lost(exc)

    def _arm_header_timer(self) -> None:
        self._header_timer = self.loop.call_later(self.header_timeout_s, self._header_timeout)

    def _cancel_header_timer(self) -> None:
        if self._header_timer is not None:
            self._header_timer.cancel()
            self._header_timer = None

    def _header_timeout(self) -> None:
        self._header_timer = None
        if not self.transport.is_closing():
            logger.warning(
                "closing the connection from %s: no complete request headers within %g s",
                self.client,
                self.header_timeout_s,
            )
            self.transport.close()


def with_header_timeout(timeout_s: float) -> type[HeaderTimeoutProtocol]:
    """A ``HeaderTimeoutProtocol`` class bound to ``timeout_s`` (uvicorn instantiates the class itself)."""
    return type("HeaderTimeoutProtocol", (HeaderTimeoutProtocol,), {"header_timeout_s": timeout_s})


def uvicorn_config(app: FastAPI, settings: Settings, **options: Any) -> uvicorn.Config:
    """The uvicorn config of ``app``: the header timeout of ``settings`` and uvicorn ``options``.

    Args:
        app: the app (``server.main.create_app``).
        settings: its settings (``header_timeout_s``).
        **options: other ``uvicorn.Config`` options (host, port, log_level, ws, ...).

    Returns:
        The config; ``uvicorn.Server(config).run()`` serves it.
    """
    return uvicorn.Config(app, http=with_header_timeout(settings.header_timeout_s), **options)
