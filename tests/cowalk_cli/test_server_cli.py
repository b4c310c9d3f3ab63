"""``cowalk admin create`` makes the first account; there is no default one."""

import subprocess
import sys
from pathlib import Path

from fastapi.testclient import TestClient

from server.core.config import Settings
from server.main import create_app


def create_admin(data_dir: Path, username: str, password: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [
            sys.executable,
            "-m",
            "cowalk_cli",
            "admin",
            "create",
            "--username",
            username,
            "--password-stdin",
            "--data-dir",
            str(data_dir),
        ],
        input=password + "\n",
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )


def test_the_created_admin_can_log_in_and_nobody_else_can(tmp_path: Path) -> None:
    done = create_admin(tmp_path, "alice", "correct horse battery")
    assert done.returncode == 0, done.stderr
    with TestClient(create_app(Settings(data_dir=tmp_path))) as client:
        ok = client.post(
            "/api/v1/auth/login", json={"username": "alice", "password": "correct horse battery"}
        )
        assert ok.status_code == 200
        assert ok.json()["user"]["role"] == "admin"
        bad = client.post("/api/v1/auth/login", json={"username": "admin", "password": "admin"})
        assert bad.status_code == 401


def test_a_taken_name_or_a_short_password_is_refused(tmp_path: Path) -> None:
    assert create_admin(tmp_path, "alice", "correct horse battery").returncode == 0
    again = create_admin(tmp_path, "alice", "another long password")
    assert again.returncode == 2
    assert "already taken" in again.stderr
    short = create_admin(tmp_path, "bob", "short")
    assert short.returncode == 2
    assert "12 characters" in short.stderr
