"""Write the server's OpenAPI document to ``web/src/api/openapi.json`` (the dashboard's types come from it).

The dashboard's TypeScript types (``web/src/api/schema.d.ts``) are generated from this file by
``openapi-typescript`` (``npm run api-types --prefix web``). The output is deterministic, so ``--check`` fails
when the committed document is stale::

    uv run python tools/export_openapi.py           # write web/src/api/openapi.json
    uv run python tools/export_openapi.py --check   # exit 1 if it differs from what the server gives
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

from server.core.config import Settings
from server.main import create_app

OPENAPI_JSON = Path(__file__).resolve().parent.parent / "web" / "src" / "api" / "openapi.json"


def openapi_text() -> str:
    """The server's OpenAPI document as stable, indented JSON."""
    with tempfile.TemporaryDirectory() as data_dir:
        app = create_app(Settings(data_dir=Path(data_dir)))
        document = app.openapi()
        app.state.engine.dispose()
    return json.dumps(document, indent=1, sort_keys=True, ensure_ascii=False) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="exit 1 if the committed document is stale")
    args = parser.parse_args(argv)
    text = openapi_text()
    if args.check:
        if not OPENAPI_JSON.exists() or OPENAPI_JSON.read_text(encoding="utf-8") != text:
            sys.stderr.write(f"{OPENAPI_JSON} is stale: run uv run python tools/export_openapi.py\n")
            return 1
        return 0
    OPENAPI_JSON.parent.mkdir(parents=True, exist_ok=True)
    OPENAPI_JSON.write_text(text, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
