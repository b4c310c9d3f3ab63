"""``cowalk serve`` and ``cowalk admin create``: the clinic's server and its first account."""

from __future__ import annotations

import argparse
import getpass
import sys
from pathlib import Path
from typing import Any

import uvicorn

from server.core.config import Settings
from server.db.database import open_database
from server.errors import ServerError
from server.main import create_app
from server.services.accounts import create_admin
from server.serving import uvicorn_config

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8000


def register_serve(parser: argparse.ArgumentParser) -> None:
    """Declare the options of ``serve``."""
    parser.add_argument("--host", default=DEFAULT_HOST, help=f"address to bind (default {DEFAULT_HOST})")
    parser.add_argument("--port", type=int, default=DEFAULT_PORT, help=f"port (default {DEFAULT_PORT})")
    parser.add_argument("--data-dir", type=Path, help="data folder (default $COWALK_DATA_DIR or ./data)")
    parser.set_defaults(handler=run_serve)


def register_admin(parser: argparse.ArgumentParser) -> None:
    """Declare the subcommands of ``admin``."""
    commands = parser.add_subparsers(dest="admin_command", required=True, metavar="COMMAND")
    create = commands.add_parser("create", help="create an admin account (there is no default one)")
    create.add_argument("--username", required=True)
    create.add_argument(
        "--password-stdin",
        action="store_true",
        help="read the password from standard input instead of a prompt",
    )
    create.add_argument("--data-dir", type=Path, help="data folder (default $COWALK_DATA_DIR or ./data)")
    create.set_defaults(handler=run_admin_create)


def _settings(data_dir: Path | None, bind_host: str | None = None) -> Settings:
    overrides: dict[str, Any] = {}
    if data_dir is not None:
        overrides["data_dir"] = data_dir
    if bind_host is not None:
        overrides["bind_host"] = bind_host
    settings = Settings(**overrides)
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    return settings


def run_serve(args: argparse.Namespace) -> int:
    """Serve the API with uvicorn until Ctrl-C."""
    settings = _settings(args.data_dir, args.host)
    app = create_app(settings)
    uvicorn.Server(uvicorn_config(app, settings, host=args.host, port=args.port, log_level="info")).run()
    return 0


def run_admin_create(args: argparse.Namespace) -> int:
    """Create the first (or another) admin account."""
    if args.password_stdin:
        password = sys.stdin.readline().rstrip("\n")
    else:
        password = getpass.getpass("password (12 characters or more): ")
        if getpass.getpass("again: ") != password:
            print("cowalk: error: the passwords differ", file=sys.stderr)
            return 2
    database = open_database(_settings(args.data_dir))
    try:
        with database.session_factory() as db:
            create_admin(db, args.username, password)
    except (ServerError, ValueError) as exc:
        print(f"cowalk: error: {exc}", file=sys.stderr)
        return 2
    finally:
        database.engine.dispose()
    print(f"admin {args.username!r} created")
    return 0
