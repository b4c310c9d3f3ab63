"""The dashboard's committed OpenAPI document (its TypeScript types come from it) matches the server."""

from __future__ import annotations

from tests.tool_scripts import load_tool


def test_the_committed_openapi_document_is_what_the_server_serves() -> None:
    tool = load_tool("export_openapi")
    assert tool.OPENAPI_JSON.read_text(encoding="utf-8") == tool.openapi_text(), (
        "web/src/api/openapi.json is stale: run `uv run python tools/export_openapi.py` "
        "and `npm run api-types --prefix web`"
    )
