"""The cross-site request check: a cookie-authenticated state-changing request must come from our origin.

``SameSite=Strict`` keeps the login cookie off requests started by other *sites*, but every port of the
same host is the same site: a page on ``http://127.0.0.1:9000`` could POST ``/sessions/1/stop`` (or start,
take control, revoke a device) to ``http://127.0.0.1:8000`` with the therapist's cookie. So every POST, PUT,
PATCH and DELETE that carries the session cookie and no bearer token must name its origin (``Origin``, or
else ``Referer``), and that origin must be the server's own (same host and port as ``Host``: the dashboard's
pages, so STOP always passes) or one of ``Settings.allowed_origins``. Bearer-token requests are not
affected: a browser never adds that header by itself. A request without a cookie that names a foreign
origin is refused too (a forged login would sign the victim into the attacker's account).
"""

from __future__ import annotations

import logging

from starlette.datastructures import Headers
from starlette.requests import cookie_parser
from starlette.responses import JSONResponse
from starlette.types import ASGIApp, Receive, Scope, Send

from server.core import origins
from server.core.config import API_V1_PREFIX, SESSION_COOKIE_NAME

logger = logging.getLogger(__name__)

STATE_CHANGING_METHODS = frozenset({"POST", "PUT", "PATCH", "DELETE"})
LOGIN_PATH = f"{API_V1_PREFIX}/auth/login"
"""It checks a password, not the cookie: a stale cookie on it needs no Origin (a foreign one is refused)."""


def _has_session_cookie(headers: Headers) -> bool:
    return SESSION_COOKIE_NAME in cookie_parser(headers.get("cookie", ""))


def _has_bearer(headers: Headers) -> bool:
    scheme, _, credentials = headers.get("authorization", "").partition(" ")
    return scheme.lower() == "bearer" and bool(credentials.strip())


def refusal(path: str, headers: Headers, allowed_origins: list[str]) -> str | None:
    """Why a state-changing request is refused as cross-site, or None to let it through.

    Args:
        path: the request's path (the login is not authenticated by the cookie it may carry).
        headers: the request's headers.
        allowed_origins: ``Settings.allowed_origins``.
    """
    if _has_bearer(headers):
        return None
    origin = headers.get("origin")
    if origin is None and (referer := headers.get("referer")) is not None:
        origin = origins.referer_origin(referer)
    host = headers.get("host", "")
    if origin is None:
        if _has_session_cookie(headers) and path != LOGIN_PATH:
            return "cross-site request refused: a request signed in by cookie must send Origin or Referer"
        return None
    if origins.origin_allowed(origin, host, allowed_origins):
        return None
    return (
        f"cross-site request refused: origin {origin!r} is not this server's ({host!r}) "
        "nor one of its allowed origins"
    )


class CrossSiteRequestGuard:
    """ASGI middleware answering 403 to cross-site state-changing requests (see the module docstring)."""

    def __init__(self, app: ASGIApp, allowed_origins: list[str]) -> None:
        """Args:
        app: the wrapped app.
        allowed_origins: ``Settings.allowed_origins``.
        """
        self.app = app
        self.allowed_origins = list(allowed_origins)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        """Refuse a cross-site state-changing HTTP request before the app sees it."""
        if scope["type"] == "http" and scope["method"] in STATE_CHANGING_METHODS:
            headers = Headers(scope=scope)
            reason = refusal(scope["path"], headers, self.allowed_origins)
            if reason is not None:
                credentials = "with the session cookie" if _has_session_cookie(headers) else "without cookie"
                logger.warning("%s %s %s: %s", scope["method"], scope["path"], credentials, reason)
                await JSONResponse({"detail": reason}, status_code=403)(scope, receive, send)
                return
        await self.app(scope, receive, send)
