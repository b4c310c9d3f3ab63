"""The dashboard's committed OpenAPI document (its TypeScript types come from it) matches the server."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parents[2]


def _tool() -> ModuleType:
    spec = importlib.util.spec_from_file_location("export_openapi", ROOT / "tools" / "export_openapi.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["export_openapi"] = module
    spec.loader.exec_module(module)
    return module


def test_the_committed_openapi_document_is_what_the_server_serves() -> None:
    tool = _tool()
    assert tool.OPENAPI_JSON.read_text(encoding="utf-8") == tool.openapi_text(), (
        "web/src/api/openapi.json is stale: run `uv run python tools/export_openapi.py` "
        "and `npm run api-types --prefix web`"
    )
