"""``cowalk bridge`` as a user runs it."""

import json
import subprocess
import sys
from pathlib import Path

CAPTURE = (
    Path(__file__).parents[1]
    / "device_bridge"
    / "data"
    / "left_bus_loses_sync_120_and_drive_a_overheats.log.gz"
)


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "cowalk_cli", "bridge", *args],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )


def test_busload_prints_each_bus_under_the_limit() -> None:
    done = run_cli("busload", "--json")
    assert done.returncode == 0, done.stderr
    doc = json.loads(done.stdout)
    assert [b["name"] for b in doc["buses"]] == ["right", "left"]
    for bus in doc["buses"]:
        assert 0.5 < bus["load_fraction"] <= doc["limit"] == 0.8


def test_replay_of_a_capture_reports_the_lost_sync_and_the_hot_drive() -> None:
    done = run_cli("--replay", str(CAPTURE))
    assert done.returncode == 0, done.stderr
    last = done.stderr.replace("\r", "\n").strip().splitlines()[-1]
    assert "lost SYNC 1" in last
    assert "alarms 1" in last
    assert "replayed" in last


def test_sim_and_can_together_are_refused() -> None:
    done = run_cli("--sim", "--can", "virtual:x")
    assert done.returncode == 2
    assert "--sim" in done.stderr
