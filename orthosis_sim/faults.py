"""Fault injection: silenced nodes, dropped buses, corrupted frames and drive over-temperature.

Every frame the simulated device puts on a bus (raw PDOs and canopen's SDO, EMCY, NMT alike) passes one
``BusFaults.filter`` on its way out, so an injected fault hides a node or a bus completely.
"""

from __future__ import annotations

import logging
import random
from dataclasses import dataclass, field

import can

from cowalk import can_layout as lay

logger = logging.getLogger(__name__)

CORRUPTION_KINDS = ("dlc", "garbage", "cob_id")
"""How a corrupted frame is spoiled: a wrong DLC, random payload bytes, or an identifier nobody uses."""
UNKNOWN_NODE_IDS = range(0x20, 0x80)
"""Node ids of no node on the bus: a corrupted identifier is a PDO of one of them."""


def producer_of(cob_id: int) -> int:
    """The node id that transmits a CANopen frame (CiA 301 pre-defined connection set).

    NMT (0x000) and SYNC (0x080) come from the controller, the NMT master and SYNC producer.
    """
    if cob_id in (0x000, lay.SYNC_COB_ID):
        return lay.CONTROLLER_NODE_ID
    return cob_id & 0x7F


@dataclass
class BusFaults:
    """The injected faults of one bus and what they did.

    Attributes:
        name: the bus (``right`` or ``left``).
        dropped: no frame at all goes out, and nothing that arrives is read.
        silenced: node ids whose frames are held back.
        corrupt_fraction: share of the outgoing frames spoiled, 0..1.
        frames_sent: frames that left (corrupted ones included).
        frames_held: frames held back by ``dropped`` or ``silenced``.
        frames_corrupted: frames spoiled, per kind.
    """

    name: str
    dropped: bool = False
    silenced: frozenset[int] = frozenset()
    corrupt_fraction: float = 0.0
    frames_sent: int = 0
    frames_held: int = 0
    frames_corrupted: dict[str, int] = field(default_factory=lambda: dict.fromkeys(CORRUPTION_KINDS, 0))
    _rng: random.Random = field(default_factory=random.Random)

    @property
    def active(self) -> bool:
        """True when any fault acts on this bus."""
        return self.dropped or bool(self.silenced) or self.corrupt_fraction > 0.0

    def filter(self, msg: can.Message) -> can.Message | None:
        """The frame to send instead of ``msg``, or None to hold it back."""
        if self.dropped or (self.silenced and producer_of(msg.arbitration_id) in self.silenced):
            self.frames_held += 1
            return None
        self.frames_sent += 1
        if self.corrupt_fraction > 0.0 and self._rng.random() < self.corrupt_fraction:
            return self._corrupt(msg)
        return msg

    def reseed(self, seed: int) -> None:
        """Restart the corruption's random draws."""
        self._rng = random.Random(seed)

    def _corrupt(self, msg: can.Message) -> can.Message:
        kind = CORRUPTION_KINDS[self._rng.randrange(len(CORRUPTION_KINDS))]
        self.frames_corrupted[kind] += 1
        data = bytes(msg.data)
        cob_id = msg.arbitration_id
        if kind == "dlc":
            # A DLC the layout never uses for this identifier: one byte more, or one less.
            data = data + bytes([self._rng.randrange(256)]) if len(data) < 8 else data[:-1]
        elif kind == "garbage":
            data = bytes(self._rng.randrange(256) for _ in data)
        else:
            base = 0x180 + 0x100 * self._rng.randrange(4)
            cob_id = base + self._rng.choice(UNKNOWN_NODE_IDS)
        return can.Message(arbitration_id=cob_id, data=data, is_extended_id=False, check=False)


class FaultInjector:
    """The fault injection API of a ``SimulatedDevice`` (``device.faults``).

    Faults stay until they are removed; a drive's over-temperature *fault* stays after the injection is
    removed until the controller's fault reset (0x2003 = 1), as on the real device.
    """

    def __init__(self, bus_names: tuple[str, ...]) -> None:
        """Args:
        bus_names: the buses of the device.
        """
        self.buses = {name: BusFaults(name) for name in bus_names}
        self._over_temperature: set[tuple[str, int]] = set()

    def _bus_names(self, bus: str | None) -> tuple[str, ...]:
        if bus is None:
            return tuple(self.buses)
        if bus not in self.buses:
            raise KeyError(f"bus must be one of {sorted(self.buses)}, got {bus!r}")
        return (bus,)

    def silence_node(self, node_id: int, bus: str | None = None, silent: bool = True) -> None:
        """Stop (or with ``silent=False`` resume) every frame of a node, heartbeat included.

        Args:
            node_id: 1 controller (also SYNC and NMT), 2/3 drives.
            bus: one bus, or None for both.
            silent: True to silence, False to let it talk again.
        """
        for name in self._bus_names(bus):
            faults = self.buses[name]
            faults.silenced = faults.silenced | {node_id} if silent else faults.silenced - {node_id}
        logger.info("node %s on %s: silenced=%s", node_id, bus or "both buses", silent)

    def drop_bus(self, bus: str, dropped: bool = True) -> None:
        """Take a bus down (no frames either way), or bring it back with ``dropped=False``."""
        for name in self._bus_names(bus):
            self.buses[name].dropped = dropped
        logger.info("bus %s dropped=%s", bus, dropped)

    def corrupt_frames(self, fraction: float, seed: int = 0, bus: str | None = None) -> None:
        """Spoil a share of the outgoing frames (wrong DLC, garbage bytes or unknown COB-IDs), seeded.

        Args:
            fraction: share of frames, 0 (off) to 1.
            seed: seed of the draws (which frames, which kind).
            bus: one bus, or None for both (each bus draws from ``seed`` + its index).
        """
        if not 0.0 <= fraction <= 1.0:
            raise ValueError(f"fraction must be within [0, 1], got {fraction!r}")
        for i, name in enumerate(self._bus_names(bus)):
            self.buses[name].corrupt_fraction = fraction
            self.buses[name].reseed(seed + i)
        logger.info("corrupting %s of the frames on %s (seed %s)", fraction, bus or "both buses", seed)

    def drive_over_temperature(self, bus: str, node_id: int, hot: bool = True) -> None:
        """Inject (or clear) an over-temperature of one drive.

        Args:
            bus: the leg's bus.
            node_id: 2 (pulley A) or 3 (pulley B).
            hot: True to inject, False to clear the cause (the fault stays until reset).
        """
        self._bus_names(bus)
        if node_id not in (lay.DRIVE_A_NODE_ID, lay.DRIVE_B_NODE_ID):
            raise KeyError(
                f"node_id must be a drive ({lay.DRIVE_A_NODE_ID}, {lay.DRIVE_B_NODE_ID}), got {node_id}"
            )
        if hot:
            self._over_temperature.add((bus, node_id))
        else:
            self._over_temperature.discard((bus, node_id))
        logger.info("drive %s on %s over-temperature=%s", node_id, bus, hot)

    def is_over_temperature(self, bus: str, node_id: int) -> bool:
        """True while an over-temperature is injected on that drive."""
        return (bus, node_id) in self._over_temperature

    def clear(self) -> None:
        """Remove every injected fault (latched device faults stay until reset)."""
        for faults in self.buses.values():
            faults.dropped = False
            faults.silenced = frozenset()
            faults.corrupt_fraction = 0.0
        self._over_temperature.clear()
