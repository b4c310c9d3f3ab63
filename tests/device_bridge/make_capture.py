"""Write the committed capture ``data/left_bus_loses_sync_120_and_drive_a_overheats.log.gz``.

Scripted from ``cowalk.can_layout`` (``bridge_traffic``), not from the simulator: 200 SYNC cycles on both
leg buses at 1 kHz, the left bus loses cycle 120, and the right leg's drive A sends an over-temperature
EMCY in cycle 150. Run ``uv run python tests/device_bridge/make_capture.py`` to regenerate it.
"""

from __future__ import annotations

import pathlib
import sys

import can

sys.path.insert(0, str(pathlib.Path(__file__).parent))
from bridge_traffic import cycle_frames, emcy

from cowalk.can_layout import DRIVE_A_NODE_ID, EMCY_DRIVE_OVER_TEMPERATURE

CAPTURE = pathlib.Path(__file__).parent / "data" / "left_bus_loses_sync_120_and_drive_a_overheats.log.gz"
N_CYCLES = 200
LOST_LEFT_CYCLE = 120
EMCY_CYCLE = 150
START_S = 1_700_000_000.0


def capture_frames() -> list[can.Message]:
    """Every frame of the capture in bus order, channel 0 right / 1 left, timestamped."""
    frames = []
    for k in range(N_CYCLES):
        t = START_S + k * 1e-3
        for leg in (0, 1):
            if leg == 1 and k == LOST_LEFT_CYCLE:
                continue
            cycle = cycle_frames(leg, k, timestamp=t)
            if leg == 0 and k == EMCY_CYCLE:
                cycle.append(
                    emcy(DRIVE_A_NODE_ID, EMCY_DRIVE_OVER_TEMPERATURE, 0x09, b"\x00\x00\x00\x00\x55", t)
                )
            for i, msg in enumerate(cycle):
                msg.channel = leg
                msg.timestamp = t + leg * 5e-4 + i * 2e-5
            frames += cycle
    return frames


def write_capture(path: pathlib.Path = CAPTURE) -> None:
    """Write the capture (candump -L text, gzip) to ``path``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with can.Logger(path) as writer:
        for msg in capture_frames():
            writer.on_message_received(msg)


if __name__ == "__main__":
    write_capture()
