"""Serves the built web dashboard (``web/dist``) at ``/``, beside the API, on the same origin.

Same origin means the HttpOnly login cookie and the live WebSocket need no CORS. The screens use hash
routes, so only ``/`` (the page) and ``/assets/*`` (hashed, immutable files) are served. When the dashboard
has not been built, ``/`` answers 503 with the command that builds it, and the API works as before.
"""

from __future__ import annotations

from pathlib import Path

from fastapi import FastAPI
from fastapi.responses import FileResponse, HTMLResponse, Response
from fastapi.staticfiles import StaticFiles
from starlette.types import Scope

CONTENT_SECURITY_POLICY = "; ".join(
    (
        "default-src 'self'",
        "script-src 'self'",
        "style-src 'self' 'unsafe-inline'",  # uPlot and the charts position elements with inline styles
        "img-src 'self' data: blob:",
        "connect-src 'self'",  # fetch and the live WebSocket, same origin only
        "frame-src 'self'",  # the 3D view, proxied under /api/v1/viewer3d/
        "frame-ancestors 'none'",
        "base-uri 'none'",
        "form-action 'self'",
    )
)
"""The dashboard page's CSP: nothing loads from anywhere but this server."""

NOT_BUILT_PAGE = """<!doctype html><html lang="en"><meta charset="utf-8">
<title>COWALK dashboard not built</title>
<body style="font-family: system-ui; margin: 3rem"><h1>The dashboard has not been built</h1>
<p>Run <code>make setup</code> (or <code>npm ci --prefix web &amp;&amp; npm run build --prefix web</code>) and
reload. The API is available under <a href="/docs">/docs</a>.</p></body></html>"""


class ImmutableAssets(StaticFiles):
    """Hashed build files: cached for a year, never revalidated."""

    async def get_response(self, path: str, scope: Scope) -> Response:
        response = await super().get_response(path, scope)
        if response.status_code == 200:
            response.headers["Cache-Control"] = "public, max-age=31536000, immutable"
        return response


def mount_dashboard(app: FastAPI, web_dir: Path) -> None:
    """Add ``GET /`` (the page, never cached) and ``/assets`` (the build) to ``app``."""
    index = web_dir / "index.html"
    assets = web_dir / "assets"

    @app.get("/", include_in_schema=False, response_model=None)
    def dashboard() -> Response:
        if not index.is_file():
            return HTMLResponse(NOT_BUILT_PAGE, status_code=503)
        return FileResponse(
            index,
            media_type="text/html",
            headers={
                "Cache-Control": "no-cache",
                "Content-Security-Policy": CONTENT_SECURITY_POLICY,
                "X-Content-Type-Options": "nosniff",
                "Referrer-Policy": "same-origin",
            },
        )

    app.mount("/assets", ImmutableAssets(directory=assets, check_dir=False), name="dashboard-assets")
