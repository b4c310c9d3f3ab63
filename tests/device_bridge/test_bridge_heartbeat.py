"""Heartbeat consumer timeouts in simulated time and on the buses' own time, recovery, the bridge's own
heartbeat frames and its lateness condition."""

from __future__ import annotations

import can
import pytest
from bridge_traffic import LEGS, heartbeat, sync

from cowalk.can_layout import (
    BRIDGE_NODE_ID,
    CONTROLLER_NODE_ID,
    DRIVE_A_NODE_ID,
    DRIVE_B_NODE_ID,
    EMCY_BRIDGE_BEHIND,
    EMCY_HEARTBEAT_LOST,
)
from device_bridge.alarms import AlarmBook, AlarmSource
from device_bridge.bridge import Bridge
from device_bridge.heartbeat import HEARTBEAT_TIMEOUT_S, HeartbeatConsumer, HeartbeatProducer, NodeState
from device_bridge.lateness import ALL_BUSES, CLEAR_AFTER_S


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


# -- heartbeat timeouts on the buses' own time, and the bridge's own lateness ----------------------------

NODES = (CONTROLLER_NODE_ID, DRIVE_A_NODE_ID, DRIVE_B_NODE_ID)
STEP_S = 0.001
"""The scripted buses carry a SYNC every 1 ms and each node's heartbeat every 100 ms."""


class ScriptedBuses:
    """The device's side of two ``virtual`` buses whose frames keep the timestamps the script gives them
    (as a CAN interface stamps frames on arrival, whether or not the bridge is reading)."""

    def __init__(self, name: str) -> None:
        self.device = {
            leg: can.Bus(interface="virtual", channel=f"{name}-{leg}", preserve_timestamps=True)
            for leg in LEGS
        }
        self.bridge_side = {leg: can.Bus(interface="virtual", channel=f"{name}-{leg}") for leg in LEGS}
        self.silent_after_s: dict[int, float] = {}
        """Node → the time after which it sends no heartbeat (on both buses)."""

    def send_ms(self, k: int) -> None:
        """Every frame of millisecond ``k`` on both buses, stamped ``k`` ms."""
        t = k * STEP_S
        for bus in self.device.values():
            bus.send(sync(k % 240 + 1, timestamp=t))
            if k % 100 == 0:
                for node in NODES:
                    if not (node in self.silent_after_s and t > self.silent_after_s[node]):
                        bus.send(heartbeat(node, timestamp=t))

    def close(self) -> None:
        for bus in self.device.values():
            bus.shutdown()


def _bridge(buses: ScriptedBuses, now: list[float]) -> Bridge:
    return Bridge(buses.bridge_side, clock=lambda: now[0], produce_heartbeat=False, owns_buses=True)


def _lost(bridge: Bridge) -> list[tuple[str, int]]:
    return [(t.bus, t.node) for t in bridge.heartbeats.transitions if t.new is NodeState.LOST]


def test_heartbeats_queued_while_the_bridge_was_starved_lose_no_node_and_raise_one_lateness_condition() -> (
    None
):
    buses = ScriptedBuses("hb-starved")
    now = [0.0]
    bridge = _bridge(buses, now)
    on_time_ms, starved_ms = 100, 600
    try:
        for k in range(on_time_ms + 1):  # 0..100 ms: handled as they come
            buses.send_ms(k)
            now[0] = k * STEP_S
            bridge.poll()
        for k in range(on_time_ms + 1, on_time_ms + starved_ms + 1):  # the bridge's process gets no CPU
            buses.send_ms(k)
        now[0] = (on_time_ms + starved_ms) * STEP_S
        while bridge.poll(max_frames=64):  # it works through the queue in bounded polls, late
            now[0] += STEP_S / 10
        alarms = bridge.active_alarms()
    finally:
        bridge.close()
        buses.close()

    assert _lost(bridge) == []
    assert all(state is NodeState.OPERATIONAL for state in _node_states(bridge).values())
    [alarm] = alarms
    assert (alarm.source, alarm.code, alarm.node, alarm.bus) == (
        AlarmSource.BRIDGE,
        EMCY_BRIDGE_BEHIND,
        BRIDGE_NODE_ID,
        ALL_BUSES,
    )
    assert "too busy" in alarm.text and "late" in alarm.text
    # The queue it woke to spanned the starved frames: the first stamped 101 ms, the last 700 ms.
    assert bridge.lateness.worst_s == pytest.approx((starved_ms - 1) * STEP_S)


def _node_states(bridge: Bridge) -> dict[tuple[str, int], NodeState]:
    return {(n.bus, n.node): n.state for n in bridge.status().nodes}


def test_a_silent_node_is_still_lost_after_the_timeout_on_the_bus_time() -> None:
    buses = ScriptedBuses("hb-silent")
    silent_after_s = 0.3
    buses.silent_after_s[DRIVE_A_NODE_ID] = silent_after_s  # its last heartbeat: 300 ms
    now = [0.0]
    bridge = _bridge(buses, now)
    lost_at_ms = round((silent_after_s + HEARTBEAT_TIMEOUT_S) / STEP_S)
    try:
        for k in range(lost_at_ms):
            buses.send_ms(k)
            now[0] = k * STEP_S
            bridge.poll()
        before = _lost(bridge)
        buses.send_ms(lost_at_ms)
        now[0] = lost_at_ms * STEP_S
        bridge.poll()
        alarms = bridge.active_alarms()
    finally:
        bridge.close()
        buses.close()

    assert before == []
    assert sorted(_lost(bridge)) == sorted((leg, DRIVE_A_NODE_ID) for leg in LEGS)
    assert {(a.source, a.code, a.node) for a in alarms} == {(AlarmSource.HEARTBEAT, EMCY_HEARTBEAT_LOST, 2)}


def test_the_lateness_condition_clears_once_the_bridge_has_kept_up_for_a_while() -> None:
    buses = ScriptedBuses("hb-late-clears")
    now = [0.0]
    bridge = _bridge(buses, now)
    late_ms, step_ms = 300, 10
    cleared_at_s: float | None = None
    try:
        buses.send_ms(0)
        bridge.poll()
        for k in range(1, late_ms + 1):  # a 300 ms backlog, handled in one go at 300 ms
            buses.send_ms(k)
        now[0] = late_ms * STEP_S
        bridge.poll()
        raised = [a.source for a in bridge.active_alarms()]
        k = late_ms
        while cleared_at_s is None and k < late_ms + 2 * round(CLEAR_AFTER_S / STEP_S):
            for _ in range(step_ms):  # then on time: a poll every 10 ms
                k += 1
                buses.send_ms(k)
            now[0] = k * STEP_S
            bridge.poll()
            if not bridge.active_alarms():
                cleared_at_s = now[0]
    finally:
        bridge.close()
        buses.close()

    assert raised == [AlarmSource.BRIDGE]
    assert bridge.alarms.raised_total == 1
    # Kept up from the 300 ms poll on: clear at the first poll CLEAR_AFTER_S after it.
    assert cleared_at_s == pytest.approx(late_ms * STEP_S + CLEAR_AFTER_S)
