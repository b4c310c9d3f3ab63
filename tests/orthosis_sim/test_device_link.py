"""The socketcand link: python-can's stock client in this process, the simulator in another."""

from __future__ import annotations

import itertools
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import can
import canopen
import pytest

from cowalk import can_layout as lay
from orthosis_sim import CONTROLLER_EDS, LinkServer, SimulatedDevice, load_object_dictionary

ROOT = Path(__file__).resolve().parents[2]
START_TIMEOUT_S = 60.0


@pytest.fixture
def server() -> Iterator[tuple[subprocess.Popen[str], int]]:
    """``python -m orthosis_sim --port 0`` in a subprocess; killed by its PID afterwards."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "orthosis_sim", "--port", "0", "--seed", "1"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    try:
        lines: queue.Queue[str] = queue.Queue()
        assert proc.stdout is not None
        stdout = proc.stdout
        threading.Thread(target=lambda: lines.put(stdout.readline()), daemon=True).start()
        line = lines.get(timeout=START_TIMEOUT_S)
        assert line.startswith("PORT "), line
        yield proc, int(line.split()[1])
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        if proc.stdout is not None:
            proc.stdout.close()


def test_a_socketcand_client_receives_sync_and_pdos_and_its_sdo_write_is_applied(
    server: tuple[subprocess.Popen[str], int],
) -> None:
    _, port = server
    bus = can.Bus(interface="socketcand", host="127.0.0.1", port=port, channel="can1")
    network = canopen.Network(bus)
    try:
        frames: list[can.Message] = []
        deadline = time.monotonic() + 2.0
        while len(frames) < 600 and time.monotonic() < deadline:
            if (msg := bus.recv(0.5)) is not None:
                frames.append(msg)
        syncs = [m.data[0] for m in frames if m.arbitration_id == lay.SYNC_COB_ID]
        assert len(syncs) >= 50
        assert all((b - a) % lay.SYNC_COUNTER_OVERFLOW == 1 for a, b in itertools.pairwise(syncs))
        tpdo1 = [m for m in frames if m.arbitration_id == lay.CONTROLLER_TPDO1.cob_id]
        assert len(tpdo1) >= 50 and {m.dlc for m in tpdo1} == {lay.CONTROLLER_TPDO1.dlc}

        network.connect()
        node = network.add_node(lay.CONTROLLER_NODE_ID, load_object_dictionary(CONTROLLER_EDS, 1))
        node.sdo.RESPONSE_TIMEOUT = 2.0
        node.sdo[lay.OBJ_ASSISTANCE][2].raw = 250
        assert node.sdo[lay.OBJ_ASSISTANCE][2].raw == 250
        node.sdo[lay.OBJ_WALK].raw = 0
        assert node.sdo[lay.OBJ_APPLIED][4].raw == 0
    finally:
        network.disconnect()


def test_the_client_sees_the_socket_close_when_the_server_is_killed(
    server: tuple[subprocess.Popen[str], int],
) -> None:
    proc, port = server
    bus = can.Bus(interface="socketcand", host="127.0.0.1", port=port, channel="can0")
    try:
        assert bus.recv(2.0) is not None
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        started = time.monotonic()
        while bus.recv(0.5) is not None:  # what was already in flight
            assert time.monotonic() - started < 5.0
        assert time.monotonic() - started < 5.0
        hello = can.Message(arbitration_id=0x710, data=b"\x05", is_extended_id=False)
        with pytest.raises(OSError):
            for _ in range(20):
                bus.send(hello)
                time.sleep(0.05)
    finally:
        bus.shutdown()


def test_the_server_shuts_down_cleanly_on_sigterm(server: tuple[subprocess.Popen[str], int]) -> None:
    proc, _ = server
    os.kill(proc.pid, signal.SIGTERM)
    assert proc.wait(timeout=10) == 0


def test_an_in_process_link_forwards_both_ways_and_forgets_a_client_that_left(
    device: SimulatedDevice,
) -> None:
    link = LinkServer({"can0": device.channel_of("right"), "can1": device.channel_of("left")})
    port = link.start()
    try:
        bus = can.Bus(interface="socketcand", host="127.0.0.1", port=port, channel="can0")
        try:
            heartbeat = can.Message(arbitration_id=0x710, data=b"\x05", is_extended_id=False)
            bus.send(heartbeat)
            deadline = time.monotonic() + 5.0
            consumer = device.heartbeat_consumer("right")
            while consumer.heartbeats == 0:
                assert time.monotonic() < deadline
                device.cycle()
                time.sleep(0.001)
            device.run_cycles(10)
            received = [bus.recv(2.0) for _ in range(60)]
            assert all(m is not None for m in received)
            assert link.clients == 1
        finally:
            bus.shutdown()
        deadline = time.monotonic() + 5.0
        while link.clients:
            assert time.monotonic() < deadline
            device.cycle()
            time.sleep(0.01)
    finally:
        link.stop()
