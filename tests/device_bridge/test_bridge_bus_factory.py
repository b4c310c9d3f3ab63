"""Bus specifications: the links the bridge opens, and clear refusals of bad ones."""

from __future__ import annotations

import socket
import threading

import can
import pytest
from bridge_traffic import sync

from device_bridge.bus_factory import BusSpec, open_buses, parse_bus_spec, virtual_channel
from device_bridge.errors import BridgeError, BusSpecError


def test_socketcan_names_one_interface_per_leg_right_first() -> None:
    assert parse_bus_spec("socketcan:can0,can1") == BusSpec("socketcan", {"right": "can0", "left": "can1"})


def test_virtual_channels_are_the_name_with_the_leg_appended() -> None:
    assert parse_bus_spec("virtual:sim") == BusSpec("virtual", {"right": "sim-right", "left": "sim-left"})
    assert virtual_channel("sim", "left") == "sim-left"


@pytest.mark.parametrize("host", ["127.0.0.1", "localhost", "[::1]", "127.0.0.2"])
def test_socketcand_on_loopback_uses_can0_for_right_and_can1_for_left(host: str) -> None:
    spec = parse_bus_spec(f"socketcand:{host}:29536")
    assert spec.channels == {"right": "can0", "left": "can1"}
    assert (spec.host, spec.port) == (host.strip("[]"), 29536)


@pytest.mark.parametrize(
    ("spec", "expected"),
    [
        ("", "expected socketcan:IFACE_RIGHT,IFACE_LEFT, virtual:NAME or socketcand:HOST:PORT"),
        ("can0", "expected socketcan"),
        ("pcan:PCAN_USBBUS1", "unknown link 'pcan'"),
        ("socketcan:can0", "two different interfaces"),
        ("socketcan:can0,can0", "two different interfaces"),
        ("virtual:", "expected socketcan"),
        ("virtual:a b", "plain name"),
        ("socketcand:127.0.0.1", "HOST:PORT"),
        ("socketcand:127.0.0.1:0", "HOST:PORT"),
        ("socketcand:192.168.1.20:29536", "expected a loopback address"),
        ("socketcand:device.example.org:29536", "expected a loopback address"),
    ],
)
def test_bad_specifications_are_refused_naming_what_was_expected(spec: str, expected: str) -> None:
    with pytest.raises(BusSpecError, match=expected) as caught:
        parse_bus_spec(spec)
    assert isinstance(caught.value, BridgeError)
    assert isinstance(caught.value, ValueError)


def test_virtual_buses_open_on_the_leg_channels() -> None:
    buses = open_buses("virtual:factory")
    device = can.Bus(interface="virtual", channel="factory-left")
    try:
        device.send(sync(9))
        got_left = buses["left"].recv(timeout=1.0)
        got_right = buses["right"].recv(timeout=0.0)
    finally:
        device.shutdown()
        for bus in buses.values():
            bus.shutdown()

    assert got_left is not None and bytes(got_left.data) == b"\x09"
    assert got_right is None


def _read_until_close(conn: socket.socket) -> str:
    text = b""
    while not text.endswith(b">"):
        chunk = conn.recv(1)
        if not chunk:
            break
        text += chunk
    return text.decode().strip()


def test_socketcand_buses_open_against_a_loopback_server_and_carry_frames() -> None:
    server = socket.create_server(("127.0.0.1", 0))
    port = server.getsockname()[1]
    opened: list[str] = []
    sent: list[str] = []

    def serve() -> None:
        conns = []
        for _ in range(2):
            conn, _ = server.accept()
            conn.settimeout(5.0)
            conn.sendall(b"< hi >")
            opened.append(_read_until_close(conn))
            conn.sendall(b"< ok >")
            _read_until_close(conn)  # < rawmode >
            conn.sendall(b"< ok >")
            conns.append(conn)
        conns[1].sendall(b"< frame 080 12.500000 07 >")
        sent.append(_read_until_close(conns[0]))
        for conn in conns:
            conn.close()

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    buses = open_buses(f"socketcand:127.0.0.1:{port}")
    try:
        msg = buses["left"].recv(timeout=5.0)
        buses["right"].send(can.Message(arbitration_id=0x710, data=b"\x05", is_extended_id=False))
        thread.join(timeout=5.0)
    finally:
        for bus in buses.values():
            bus.shutdown()
        server.close()

    assert opened == ["< open can0 >", "< open can1 >"]
    assert msg is not None and (msg.arbitration_id, bytes(msg.data)) == (0x080, b"\x07")
    assert sent == ["< send 710 1 5 >"]
