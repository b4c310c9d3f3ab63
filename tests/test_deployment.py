"""The docker/ files cannot be run here (no Docker engine): check what can be checked without one."""

import re
import tomllib
from pathlib import Path

import yaml

from cowalk_cli.main import build_parser
from server.core.config import DEFAULT_WEB_DIR

ROOT = Path(__file__).resolve().parents[1]
DOCKER = ROOT / "docker"


def test_every_compose_command_is_a_valid_cowalk_command() -> None:
    compose = yaml.safe_load((DOCKER / "compose.yaml").read_text("utf-8"))
    parser = build_parser()
    commands = [s["command"] for s in compose["services"].values() if "command" in s]
    assert commands
    for command in commands:
        assert command[0] == "cowalk"
        args = [re.sub(r"\$\{[^}]*\}", "token", part) for part in command[1:]]
        parsed = parser.parse_args(args)
        assert callable(parsed.handler)


def test_the_image_copies_every_package_and_runs_the_server() -> None:
    dockerfile = (DOCKER / "Dockerfile").read_text("utf-8")
    copied = set(re.findall(r"^COPY (\w+) \./\1$", dockerfile, flags=re.MULTILINE))
    project = tomllib.loads((ROOT / "pyproject.toml").read_text("utf-8"))
    packages = set(project["tool"]["hatch"]["build"]["targets"]["wheel"]["packages"])
    assert packages <= copied, packages - copied
    assert 'CMD ["cowalk", "serve", "--host", "0.0.0.0", "--port", "8000"]' in dockerfile
    assert "uv sync --locked --no-dev" in dockerfile


def test_the_image_builds_the_dashboard_from_its_lock_and_serves_it_from_the_default_web_dir() -> None:
    dockerfile = (DOCKER / "Dockerfile").read_text("utf-8")
    assert "COPY web/package.json web/package-lock.json ./" in dockerfile
    assert "RUN npm ci" in dockerfile and "RUN npm run build" in dockerfile
    assert "COPY --from=web /web/dist ./web/dist" in dockerfile  # /app/web/dist
    assert DEFAULT_WEB_DIR.relative_to(ROOT).as_posix() == "web/dist"  # the image keeps the same layout


def test_the_compose_server_marks_the_session_cookie_secure() -> None:
    compose = yaml.safe_load((DOCKER / "compose.yaml").read_text("utf-8"))
    environment = compose["services"]["server"]["environment"]
    assert str(environment["COWALK_COOKIE_SECURE"]).lower() == "true"
