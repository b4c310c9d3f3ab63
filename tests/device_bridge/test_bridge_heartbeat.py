"""Heartbeat consumer timeouts in simulated time, recovery, and the bridge's own heartbeat frames."""

from __future__ import annotations

import can
import pytest
from bridge_traffic import LEGS, heartbeat

from cowalk.can_layout import EMCY_HEARTBEAT_LOST
from device_bridge.alarms import AlarmBook, AlarmSource
from device_bridge.bridge import Bridge
from device_bridge.heartbeat import HEARTBEAT_TIMEOUT_S, HeartbeatConsumer, HeartbeatProducer, NodeState


def test_the_consumer_time_is_two_and_a_half_producer_periods() -> None:
    assert HEARTBEAT_TIMEOUT_S == pytest.approx(0.25)


def test_a_node_is_lost_at_250_ms_without_heartbeat_and_not_at_240_ms() -> None:
    bridge = Bridge(None)
    bridge.feed("right", heartbeat(2), 0.10)

    bridge.tick(0.34)
    at_240 = bridge.heartbeats.state("right", 2)
    bridge.tick(0.35)

    assert at_240 is NodeState.OPERATIONAL
    assert bridge.heartbeats.state("right", 2) is NodeState.LOST
    (alarm,) = bridge.active_alarms()
    assert (alarm.code, alarm.node, alarm.bus, alarm.source) == (
        EMCY_HEARTBEAT_LOST,
        2,
        "right",
        AlarmSource.HEARTBEAT,
    )
    assert alarm.time_s == 0.35
    assert "drive A" in alarm.text and "right" in alarm.text


def test_a_lost_node_returns_with_its_next_heartbeat_and_its_alarm_clears() -> None:
    consumer = HeartbeatConsumer(AlarmBook())
    consumer.on_heartbeat(1, 1, 0x05, 0.0)
    consumer.check(0.25)
    consumer.on_heartbeat(1, 1, 0x05, 0.40)

    assert consumer.state("left", 1) is NodeState.OPERATIONAL
    assert consumer.alarms.active() == ()
    assert [(t.old, t.new, t.time_s) for t in consumer.transitions] == [
        (NodeState.UNKNOWN, NodeState.OPERATIONAL, 0.0),
        (NodeState.OPERATIONAL, NodeState.LOST, 0.25),
        (NodeState.LOST, NodeState.OPERATIONAL, 0.40),
    ]


def test_regular_heartbeats_keep_every_node_operational_and_unheard_nodes_stay_unknown() -> None:
    bridge = Bridge(None)
    for i in range(30):
        bridge.feed("left", heartbeat(1), i * 0.1)
        bridge.tick(i * 0.1 + 0.09)

    nodes = {(n.bus, n.node): n.state for n in bridge.status(3.0).nodes}
    assert nodes[("left", 1)] is NodeState.OPERATIONAL
    assert nodes[("left", 2)] is NodeState.UNKNOWN
    assert nodes[("right", 1)] is NodeState.UNKNOWN
    assert bridge.active_alarms() == ()


@pytest.mark.parametrize(
    ("state_byte", "state"),
    [
        (0x00, NodeState.PRE_OPERATIONAL),
        (0x04, NodeState.STOPPED),
        (0x05, NodeState.OPERATIONAL),
        (0x7F, NodeState.PRE_OPERATIONAL),
        (0x85, NodeState.OPERATIONAL),
    ],
)
def test_the_heartbeat_byte_gives_the_node_state(state_byte: int, state: NodeState) -> None:
    bridge = Bridge(None)
    bridge.feed("right", heartbeat(3, state_byte), 0.0)
    assert bridge.heartbeats.state("right", 3) is state


def test_a_lost_node_is_reported_once_however_often_the_consumer_checks() -> None:
    consumer = HeartbeatConsumer(AlarmBook())
    consumer.on_heartbeat(0, 3, 0x05, 0.0)
    losses = [len(consumer.check(0.25 + i * 0.01)) for i in range(50)]

    assert losses == [1] + [0] * 49
    assert consumer.alarms.raised_total == 1


def open_pair(name: str) -> tuple[dict[str, can.BusABC], dict[str, can.BusABC]]:
    ours = {leg: can.Bus(interface="virtual", channel=f"{name}-{leg}") for leg in LEGS}
    theirs = {leg: can.Bus(interface="virtual", channel=f"{name}-{leg}") for leg in LEGS}
    return ours, theirs


def received(bus: can.BusABC) -> list[tuple[int, bytes]]:
    out = []
    while (msg := bus.recv(timeout=0.0)) is not None:
        out.append((msg.arbitration_id, bytes(msg.data)))
    return out


def test_the_bridge_sends_boot_up_then_operational_heartbeats_every_100_ms_on_both_buses() -> None:
    ours, device = open_pair("hb-producer")
    producer = HeartbeatProducer(ours)
    try:
        sent = [producer.tick(t) for t in (0.0, 0.05, 0.0999, 0.1, 0.15, 0.2, 0.55)]
        frames = {leg: received(device[leg]) for leg in LEGS}
    finally:
        for bus in (*ours.values(), *device.values()):
            bus.shutdown()

    assert sent == [4, 0, 0, 2, 0, 2, 2]
    for leg in LEGS:
        assert frames[leg] == [
            (0x710, b"\x00"),
            (0x710, b"\x05"),
            (0x710, b"\x05"),
            (0x710, b"\x05"),
            (0x710, b"\x05"),
        ]


def test_the_bridge_driven_by_its_clock_produces_its_heartbeat_from_poll() -> None:
    ours, device = open_pair("hb-bridge")
    now = [0.0]
    bridge = Bridge(ours, clock=lambda: now[0], owns_buses=True)
    try:
        for step in range(11):
            now[0] = step * 0.1
            bridge.poll()
        frames = received(device["left"])
    finally:
        bridge.close()
        for bus in device.values():
            bus.shutdown()

    assert frames == [(0x710, b"\x00")] + [(0x710, b"\x05")] * 11
