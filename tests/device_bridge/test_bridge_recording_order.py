"""A recording of the simulated device is in timestamp order and replays to exactly the live samples.

The files are read back with python-can's own readers; the loaded run starts busy-loop processes of its
own (ended by their PID) so that the recorder's handles fill up while it is away.
"""

from __future__ import annotations

import contextlib
import itertools
import os
import pathlib
import subprocess
import sys
import time
import uuid
from collections.abc import Iterator

import can
import numpy as np
import pytest
from make_capture import N_CYCLES, capture_frames

from device_bridge.bridge import Bridge
from device_bridge.decoder import SAMPLE_COLUMNS, SAMPLE_INDEX
from device_bridge.recorder import Recorder
from device_bridge.replay import recorded_frames, replay
from orthosis_sim import RealtimeRunner, SimulatedDevice

LEGS = ("right", "left")
COMPARED = [i for i, name in enumerate(SAMPLE_COLUMNS) if name != "receive_time_s"]
READERS = {".blf": can.BLFReader, ".asc": can.ASCReader, ".log": can.CanutilsLogReader}
BURST_CYCLES = 200
"""Lock-step: the device runs this many cycles between two polls, so both handles hold a backlog longer
than the decoder's 50-cycle skew limit (written one bus after the other it replayed to twice the samples)."""
LOADED_RUN_S = 3.0
BUSY_LOOP = "import time\nend = time.monotonic() + 60\nwhile time.monotonic() < end:\n    pass\n"
"""A busy loop that ends by itself after a minute even if the test could not end it."""


def file_timestamps(path: pathlib.Path) -> list[float]:
    """Timestamps of every frame of a recorded file, read by python-can's reader of its format."""
    with READERS[path.suffix](str(path)) as reader:
        return [msg.timestamp for msg in reader]


def open_taps(device: SimulatedDevice) -> dict[str, can.BusABC]:
    return {leg: can.Bus(interface="virtual", channel=device.channel_of(leg)) for leg in LEGS}


def replayed(path: pathlib.Path) -> tuple[Bridge, np.ndarray]:
    bridge = Bridge(None)
    replay(path, bridge.feed)
    bridge.decoder.flush()
    rows, n = bridge.drain(1 << 16)
    return bridge, rows[:n]


@contextlib.contextmanager
def busy_processes(n: int) -> Iterator[list[subprocess.Popen[bytes]]]:
    """``n`` busy-loop processes, each killed by its PID and reaped on exit."""
    procs = [subprocess.Popen([sys.executable, "-c", BUSY_LOOP]) for _ in range(n)]
    try:
        yield procs
    finally:
        for proc in procs:
            with contextlib.suppress(ProcessLookupError):
                os.kill(proc.pid, 9)
            proc.wait(timeout=10)


def assert_round_trip(path: pathlib.Path, live: Bridge, live_rows: np.ndarray, cycles: int) -> None:
    stamps = file_timestamps(path)
    back = sum(1 for a, b in itertools.pairwise(stamps) if b < a)
    replay_bridge, rows = replayed(path)

    assert back == 0
    assert len(live_rows) == cycles
    assert len(rows) == cycles
    assert np.array_equal(rows[:, SAMPLE_INDEX["cycle"]], np.arange(cycles))
    assert np.array_equal(rows[:, COMPARED], live_rows[:, COMPARED], equal_nan=True)
    assert replay_bridge.tally.malformed_counts() == live.tally.malformed_counts()


@pytest.mark.parametrize("suffix", [".blf", ".asc", ".log"])
def test_a_lock_step_recording_with_both_buses_backlogged_is_in_order_and_replays_cycle_for_cycle(
    tmp_path: pathlib.Path, suffix: str
) -> None:
    device = SimulatedDevice.on_virtual_buses(f"order-{uuid.uuid4().hex[:8]}")
    live_buses = open_taps(device)
    path = tmp_path / f"walk{suffix}"
    now = [0.0]
    recorder = Recorder(open_taps(device), path)
    bridge = Bridge(live_buses, clock=lambda: now[0], recorder=recorder, owns_buses=True)
    try:
        for _ in range(2000 // BURST_CYCLES):
            device.run_cycles(BURST_CYCLES)
            now[0] = device.cycle_count * 1e-3
            bridge.poll()
    finally:
        bridge.close()
        device.close()
    live_rows = bridge.drain(1 << 16)[0]

    assert_round_trip(path, bridge, live_rows, device.cycle_count)
    assert sum(1 for _ in recorded_frames(path)) == recorder.frames_written
    assert recorder.late_frames == 0


def test_a_recording_made_in_real_time_on_a_loaded_cpu_replays_cycle_for_cycle(
    tmp_path: pathlib.Path,
) -> None:
    device = SimulatedDevice.on_virtual_buses(f"loaded-{uuid.uuid4().hex[:8]}")
    path = tmp_path / "walk.blf"
    bridge = Bridge(open_taps(device), recorder=Recorder(open_taps(device), path), owns_buses=True)
    runner = RealtimeRunner(device)
    try:
        with busy_processes(max(2, os.cpu_count() or 1)):
            bridge.start()
            runner.start()
            time.sleep(LOADED_RUN_S)  # real time on purpose: the load is the wall clock's
            runner.stop()
        bridge.stop()
        bridge.poll()
    finally:
        runner.stop()
        bridge.close()
        device.close()
    live_rows = bridge.drain(1 << 16)[0]

    assert runner.error is None
    assert device.cycle_count >= 300  # the load may hold the real-time runner back
    assert_round_trip(path, bridge, live_rows, device.cycle_count)


def test_a_file_written_one_bus_batch_after_the_other_replays_in_timestamp_order(
    tmp_path: pathlib.Path,
) -> None:
    frames = capture_frames()
    # What the old recorder wrote: 40 cycles of the right bus, then the same 40 cycles of the left one.
    batches = [frames[i : i + 40 * 16] for i in range(0, len(frames), 40 * 16)]
    shuffled = [m for batch in batches for ch in (0, 1) for m in batch if m.channel == ch]
    path = tmp_path / "old_recorder.log"
    with can.Logger(path) as writer:
        for msg in shuffled:
            writer.on_message_received(msg)
    in_file = file_timestamps(path)

    order = [(bus, msg.timestamp) for bus, msg in recorded_frames(path)]
    bridge, rows = replayed(path)

    assert sum(1 for a, b in itertools.pairwise(in_file) if b < a) > 0
    assert [t for _, t in order] == sorted(in_file)
    assert len(rows) == N_CYCLES
    assert sum(bridge.tally.malformed_counts().values()) == 0
