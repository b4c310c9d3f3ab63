"""Heartbeat consumer for every node on both buses, and the bridge's own heartbeat producer.

canopen's ``NmtMaster`` keeps the last state it heard, so a dead node still reads OPERATIONAL; the
consumer here declares a node LOST when no heartbeat came for ``2.5 × 100 ms`` (CiA 301 0x1016) and
raises an alarm that its next heartbeat clears. The timeout is armed by a node's first heartbeat, as in
CiA 301: a node never heard stays UNKNOWN. Time is injected: every method takes the bridge clock in s.

A heartbeat's age is judged on the bus's own time: its frame timestamp against the newest frame seen on
that bus (plus, once the bus has gone quiet, how long the bridge has heard nothing on it). So frames that
queued while the bridge's process was starved, stamped on time by the interface, do not make a node look
lost when they are processed late. The bridge clock's age (processing time) must also have passed the
timeout: a simulated bridge clock that runs slower than the interface's stamps (lock-step tests on
``virtual`` buses, which stamp wall time) does not make nodes look lost either.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass
from enum import Enum

import can

from cowalk.can_layout import (
    BRIDGE_NODE_ID,
    CONTROLLER_NODE_ID,
    DRIVE_A_NODE_ID,
    DRIVE_B_NODE_ID,
    EMCY_HEARTBEAT_LOST,
    HEARTBEAT_BASE,
    HEARTBEAT_CONSUMER_FACTOR,
    HEARTBEAT_PRODUCER_MS,
)
from device_bridge.alarms import Alarm, AlarmBook, AlarmSource

logger = logging.getLogger(__name__)

HEARTBEAT_PERIOD_S = HEARTBEAT_PRODUCER_MS / 1000.0
"""Producer period of every node, the bridge's included (0x1017), in s."""
HEARTBEAT_TIMEOUT_S = HEARTBEAT_CONSUMER_FACTOR * HEARTBEAT_PERIOD_S
"""Consumer time (0x1016): a node is lost after this long without a heartbeat, in s (0.25)."""
_TIME_EPS_S = 1e-9  # simulated times like 0.35 - 0.1 must still reach 0.25
CONSUMED_NODES = (CONTROLLER_NODE_ID, DRIVE_A_NODE_ID, DRIVE_B_NODE_ID)
NODE_NAMES = {CONTROLLER_NODE_ID: "the controller", DRIVE_A_NODE_ID: "drive A", DRIVE_B_NODE_ID: "drive B"}


class NodeState(Enum):
    """A node's state as the heartbeat consumer sees it."""

    UNKNOWN = "unknown"
    """No heartbeat yet."""
    PRE_OPERATIONAL = "pre-operational"
    """Heartbeat byte 0x7F, or the boot-up message 0x00 (a node enters pre-operational after it)."""
    OPERATIONAL = "operational"
    """Heartbeat byte 0x05."""
    STOPPED = "stopped"
    """Heartbeat byte 0x04."""
    LOST = "lost"
    """No heartbeat for the consumer time."""


HEARTBEAT_STATES = {
    0x00: NodeState.PRE_OPERATIONAL,
    0x04: NodeState.STOPPED,
    0x05: NodeState.OPERATIONAL,
    0x7F: NodeState.PRE_OPERATIONAL,
}
"""CiA 301 heartbeat byte (toggle bit masked off) → state."""


@dataclass(frozen=True)
class NodeTransition:
    """One state change of one node.

    Attributes:
        bus: bus name.
        node: node id.
        old, new: the states.
        time_s: bridge clock at the change, in s.
    """

    bus: str
    node: int
    old: NodeState
    new: NodeState
    time_s: float


@dataclass
class NodeRecord:
    """What the consumer knows of one node.

    Attributes:
        state: current state.
        since_s: when it entered that state, in s (None while UNKNOWN).
        last_heartbeat_s: bridge clock when its last heartbeat was processed, in s.
        last_heartbeat_frame_s: that heartbeat's own timestamp (the bus's time), in s.
    """

    state: NodeState = NodeState.UNKNOWN
    since_s: float | None = None
    last_heartbeat_s: float | None = None
    last_heartbeat_frame_s: float | None = None


@dataclass
class BusTime:
    """The newest frame seen on one bus.

    Attributes:
        newest_frame_s: its timestamp (the bus's time), in s.
        seen_at_s: bridge clock when it was processed, in s.
    """

    newest_frame_s: float = float("-inf")
    seen_at_s: float = float("-inf")

    def now(self, now_s: float) -> float:
        """The bus's time at bridge time ``now_s``: its newest frame's plus how long it was quiet since."""
        return self.newest_frame_s + max(0.0, now_s - self.seen_at_s)


class HeartbeatConsumer:
    """Tracks every consumed node of every bus; raises an alarm when one is lost.

    Args:
        alarms: where lost-node alarms go.
        bus_names: buses in index order.
        nodes: node ids consumed on every bus.
        timeout_s: consumer time in s.
    """

    def __init__(
        self,
        alarms: AlarmBook,
        bus_names: tuple[str, ...] = ("right", "left"),
        nodes: tuple[int, ...] = CONSUMED_NODES,
        timeout_s: float = HEARTBEAT_TIMEOUT_S,
    ) -> None:
        self.alarms = alarms
        self.bus_names = bus_names
        self.nodes = nodes
        self.timeout_s = timeout_s
        self._records = [{n: NodeRecord() for n in nodes} for _ in bus_names]
        self._bus_times = [BusTime() for _ in bus_names]
        self.transitions: list[NodeTransition] = []
        """Every transition so far (bounded by ``MAX_TRANSITIONS``, oldest dropped)."""

    MAX_TRANSITIONS = 1000

    def is_consumed(self, node: int) -> bool:
        """Whether heartbeats of this node id are tracked."""
        return node in self.nodes

    def on_frame(self, bus: int, frame_s: float, now_s: float) -> None:
        """Note a frame of any kind on ``bus``: its timestamp ``frame_s`` and the bridge time ``now_s``."""
        bus_time = self._bus_times[bus]
        bus_time.newest_frame_s = max(frame_s, bus_time.newest_frame_s)
        bus_time.seen_at_s = now_s

    def on_heartbeat(
        self, bus: int, node: int, state_byte: int, now_s: float, frame_s: float | None = None
    ) -> bool:
        """Record a heartbeat processed at bridge time ``now_s``, stamped ``frame_s`` (None: ``now_s``).

        Returns:
            False (and changes nothing) for an undefined state byte.
        """
        state = HEARTBEAT_STATES.get(state_byte & 0x7F)
        if state is None:
            return False
        stamp_s = now_s if frame_s is None else frame_s
        self.on_frame(bus, stamp_s, now_s)
        record = self._records[bus][node]
        record.last_heartbeat_s = now_s
        record.last_heartbeat_frame_s = stamp_s
        if record.state is not state:
            if record.state is NodeState.LOST:
                self.alarms.clear(self.bus_names[bus], node, AlarmSource.HEARTBEAT)
            self._transition(bus, node, record, state, now_s)
        return True

    def check(self, now_s: float) -> list[NodeTransition]:
        """Declare lost every node whose last heartbeat is ``timeout_s`` or more old, on the bus's time and
        on the bridge clock (see the module docstring); returns the losses."""
        losses = []
        for bus, records in enumerate(self._records):
            bus_now_s = self._bus_times[bus].now(now_s)
            for node, record in records.items():
                heard_s, stamped_s = record.last_heartbeat_s, record.last_heartbeat_frame_s
                if record.state is NodeState.LOST or heard_s is None or stamped_s is None:
                    continue
                age_s = min(bus_now_s - stamped_s, now_s - heard_s)
                if age_s >= self.timeout_s - _TIME_EPS_S:
                    losses.append(self._transition(bus, node, record, NodeState.LOST, now_s))
                    self.alarms.raise_alarm(self._lost_alarm(bus, node, now_s))
        return losses

    def state(self, bus: str, node: int) -> NodeState:
        """Current state of one node."""
        return self._records[self.bus_names.index(bus)][node].state

    def records(self) -> dict[str, dict[int, NodeRecord]]:
        """Copies of every node's record, ``{bus: {node: record}}``."""
        return {
            name: {
                n: NodeRecord(r.state, r.since_s, r.last_heartbeat_s, r.last_heartbeat_frame_s)
                for n, r in recs.items()
            }
            for name, recs in zip(self.bus_names, self._records, strict=True)
        }

    def _transition(
        self, bus: int, node: int, record: NodeRecord, new: NodeState, now_s: float
    ) -> NodeTransition:
        change = NodeTransition(self.bus_names[bus], node, record.state, new, now_s)
        record.state = new
        record.since_s = now_s
        self.transitions.append(change)
        del self.transitions[: -self.MAX_TRANSITIONS]
        logger.info("node %s on the %s bus: %s -> %s", node, change.bus, change.old.value, new.value)
        return change

    def _lost_alarm(self, bus: int, node: int, now_s: float) -> Alarm:
        name = NODE_NAMES.get(node, f"node {node}")
        text = (
            f"The bridge no longer hears {name} on the {self.bus_names[bus]} leg's bus; "
            "the dashboard's view of that leg is stale."
        )
        return Alarm(EMCY_HEARTBEAT_LOST, node, self.bus_names[bus], None, now_s, text, AlarmSource.HEARTBEAT)


OWN_STATE_OPERATIONAL = 0x05
BOOT_UP = 0x00


class HeartbeatProducer:
    """The bridge's heartbeat (node 0x10) on every bus: boot-up once, then OPERATIONAL every 100 ms.

    Driven by the caller's clock: ``tick(now_s)`` sends whatever is due (in lock-step tests the test is
    the clock). Periods do not drift: the next one is due a period after the last due time, unless the
    caller fell more than a period behind.

    Args:
        buses: ``{name: bus}`` to send on.
        node_id: the bridge's node id.
        period_s: producer period in s.
    """

    def __init__(
        self,
        buses: Mapping[str, can.BusABC],
        node_id: int = BRIDGE_NODE_ID,
        period_s: float = HEARTBEAT_PERIOD_S,
    ) -> None:
        self.buses = dict(buses)
        self.node_id = node_id
        self.period_s = period_s
        self._next_due_s: float | None = None
        self.sent = 0
        """Heartbeat frames sent (per bus and period: one per bus)."""
        self.send_errors = 0

    def tick(self, now_s: float) -> int:
        """Send the boot-up message on the first call, then a heartbeat whenever one is due.

        Returns:
            Frames sent by this call.
        """
        if self._next_due_s is None:
            self._send(BOOT_UP)
            self._send(OWN_STATE_OPERATIONAL)
            self._next_due_s = now_s + self.period_s
            return 2 * len(self.buses)
        if now_s < self._next_due_s - _TIME_EPS_S:
            return 0
        self._send(OWN_STATE_OPERATIONAL)
        self._next_due_s += self.period_s
        if self._next_due_s <= now_s:
            self._next_due_s = now_s + self.period_s
        return len(self.buses)

    def _send(self, state: int) -> None:
        for name, bus in self.buses.items():
            msg = can.Message(
                arbitration_id=HEARTBEAT_BASE + self.node_id, data=bytes((state,)), is_extended_id=False
            )
            try:
                bus.send(msg, timeout=0.01)
                self.sent += 1
            except (can.CanError, OSError) as exc:  # a link socket closed by a dead peer raises OSError
                self.send_errors += 1
                if self.send_errors == 1 or self.send_errors % 1000 == 0:
                    logger.warning(
                        "heartbeat send failed on the %s bus (%s failures): %s", name, self.send_errors, exc
                    )
