"""The request-body size limit, enforced before anything parses the body.

A declared ``Content-Length`` over the limit is answered 413 without reading a byte; a body streamed
without one (chunked) is counted as it arrives and cut with 413 as soon as it passes the limit, so no
handler ever holds more than the limit in memory. WebSocket frames have their own limit (uvicorn's
``ws_max_size``).
"""

from __future__ import annotations

import logging

from starlette.datastructures import Headers
from starlette.exceptions import HTTPException
from starlette.responses import JSONResponse
from starlette.types import ASGIApp, Message, Receive, Scope, Send

logger = logging.getLogger(__name__)


class RequestBodyTooLargeError(HTTPException):
    """The body passed ``max_body_bytes`` (an HTTPException so FastAPI's body reader lets it through)."""

    def __init__(self, max_body_bytes: int) -> None:
        super().__init__(
            status_code=413,
            detail=f"request body too large: at most {max_body_bytes} bytes are accepted",
        )


class RequestBodyLimit:
    """ASGI middleware answering 413 to HTTP requests whose body passes ``max_body_bytes``."""

    def __init__(self, app: ASGIApp, max_body_bytes: int) -> None:
        """Args:
        app: the wrapped app.
        max_body_bytes: the largest body accepted, in bytes (``Settings.max_request_body_bytes``).
        """
        self.app = app
        self.max_body_bytes = max_body_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        """Refuse an oversized declared body at once, and count a streamed one as it arrives."""
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        too_large = RequestBodyTooLargeError(self.max_body_bytes)
        declared = Headers(scope=scope).get("content-length")
        if declared is not None and (not declared.isdigit() or int(declared) > self.max_body_bytes):
            await self._refuse(scope, receive, send, too_large)
            return
        received_bytes = 0
        response_started = False

        async def counted_receive() -> Message:
            nonlocal received_bytes
            message = await receive()
            if message["type"] == "http.request":
                received_bytes += len(message.get("body", b""))
                if received_bytes > self.max_body_bytes:
                    raise too_large
            return message

        async def watched_send(message: Message) -> None:
            nonlocal response_started
            response_started = response_started or message["type"] == "http.response.start"
            await send(message)

        try:
            await self.app(scope, counted_receive, watched_send)
        except RequestBodyTooLargeError as error:
            if response_started:
                raise
            await self._refuse(scope, receive, send, error)

    async def _refuse(self, scope: Scope, receive: Receive, send: Send, error: HTTPException) -> None:
        logger.warning("%s %s: %s", scope["method"], scope["path"], error.detail)
        response = JSONResponse({"detail": error.detail}, status_code=error.status_code)
        response.headers["Connection"] = "close"
        await response(scope, receive, send)
