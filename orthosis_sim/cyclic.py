"""The simulated device's cyclic PDOs: every field of both buses encoded from one vector per cycle.

Per bus the torque RPDO, each drive's TPDO1 and TPDO2 and the controller's TPDO1/TPDO2 take their values
from the simulator's telemetry row (and the drives' statuswords). Each cycle ``CyclicPdos.encode`` gathers
them into one array, turns it into wire counts with one ``PdoBlockEncoder`` pass and packs every payload
with one ``struct`` call; ``FrameSlots`` put each payload into a ``can.Message`` made once per COB-ID. The
bytes are those of ``PdoEncoder.encode`` field by field (``tests/orthosis_sim/test_pdo.py``).

python-can's ``virtual`` interface hands every receiver ``copy.deepcopy`` of a sent Message, about 10 µs
each through the generic deepcopy machinery; with a bridge and its settings handle listening that was over
half of the device's cycle. ``DeviceFrame`` copies itself with one constructor call instead.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import can
import numpy as np
import numpy.typing as npt

from cowalk import can_layout as lay
from cowalk.device import COLUMNS, leg_column
from orthosis_sim.pdo import PdoBlockEncoder

CYCLIC_PDOS: tuple[lay.PdoLayout, ...] = (
    lay.TORQUE_RPDO,
    lay.DRIVE_A_TPDO,
    lay.DRIVE_B_TPDO,
    lay.DRIVE_A_TPDO2,
    lay.DRIVE_B_TPDO2,
    lay.CONTROLLER_TPDO1,
    lay.CONTROLLER_TPDO2,
)
"""Per bus, the PDOs encoded every cycle (the drive TPDO2s are encoded every cycle and sent when due)."""
STATUSWORDS_PER_BUS = 2
"""One statusword per drive: pulley A, then pulley B."""
DRIVE_TPDO1 = {lay.DRIVE_A_NODE_ID: lay.DRIVE_A_TPDO, lay.DRIVE_B_NODE_ID: lay.DRIVE_B_TPDO}
DRIVE_TPDO2 = {lay.DRIVE_A_NODE_ID: lay.DRIVE_A_TPDO2, lay.DRIVE_B_NODE_ID: lay.DRIVE_B_TPDO2}


def source_column(leg: int, field_name: str) -> int | None:
    """The telemetry column a cyclic field is encoded from (``COLUMNS``), or None for a statusword.

    The torque RPDO's target torques are the pulley torques the DSP commands, 0x606C is the pulley velocity.
    """
    if field_name.endswith("_statusword"):
        return None
    name = field_name.replace("_target_torque", "_torque_nm").replace("_drive_velocity_", "_velocity_")
    return leg_column(leg, name)


class CyclicPdos:
    """The cyclic PDOs of the device's buses, encoded once per cycle.

    Attributes:
        encoder: the block encoder of ``CYCLIC_PDOS`` once per bus, in bus order.
        counts: the latest cycle's wire counts of every field (a new list each cycle, never mutated).
        block: the latest cycle's payloads, concatenated (``encoder.spans`` cut them out).
    """

    def __init__(self, legs: Sequence[int]) -> None:
        """Args:
        legs: the leg of each bus, in bus order (0 right, 1 left).
        """
        self.encoder = PdoBlockEncoder(CYCLIC_PDOS * len(legs))
        n_columns = len(COLUMNS)
        self._n_columns = n_columns
        # The row, then each bus's statuswords: one source array, one gather.
        self._source = np.zeros(n_columns + STATUSWORDS_PER_BUS * len(legs))
        gather = []
        for bus, leg in enumerate(legs):
            for layout in CYCLIC_PDOS:
                for f in layout.fields:
                    column = source_column(leg, f.name)
                    if column is None:
                        column = n_columns + STATUSWORDS_PER_BUS * bus + (1 if "pulley_b" in f.name else 0)
                    gather.append(column)
        self._gather = np.array(gather, dtype=np.intp)
        self.counts: list[int] = [0] * self.encoder.n_fields
        self.block = self.encoder.pack(self.counts)

    def encode(self, row: npt.NDArray[np.float64], statuswords: Sequence[int]) -> None:
        """Encode one cycle.

        Args:
            row: the cycle's telemetry row (``COLUMNS``).
            statuswords: each bus's drives' statuswords (pulley A, pulley B), in bus order.
        """
        source = self._source
        source[: self._n_columns] = row
        source[self._n_columns :] = statuswords
        self.counts = self.encoder.counts(source[self._gather])
        self.block = self.encoder.pack(self.counts)

    def position(self, bus: int, layout: lay.PdoLayout, field: int) -> int:
        """Where a field of one bus's PDO sits in ``counts``.

        Raises:
            ValueError: ``layout`` is not one of ``CYCLIC_PDOS``.
        """
        pdo = bus * len(CYCLIC_PDOS) + CYCLIC_PDOS.index(layout)
        return int(self.encoder.fields[pdo].start) + field

    def span(self, bus: int, layout: lay.PdoLayout) -> tuple[int, int]:
        """The bytes of one bus's PDO in ``block``."""
        return self.encoder.spans[bus * len(CYCLIC_PDOS) + CYCLIC_PDOS.index(layout)]


class BusPositions:
    """Where the objects the SDO servers read sit in ``CyclicPdos.counts``, for one bus."""

    def __init__(self, cyclic: CyclicPdos, bus: int) -> None:
        """Args:
        cyclic: the device's cyclic PDOs.
        bus: the bus's index.
        """
        self._process = {
            (f.index, f.subindex): cyclic.position(bus, layout, i)
            for layout in (lay.CONTROLLER_TPDO1, lay.CONTROLLER_TPDO2)
            for i, f in enumerate(layout.fields)
        }
        self._torque = tuple(cyclic.position(bus, lay.TORQUE_RPDO, i) for i in (0, 1))
        self._drive = {
            node_id: {f.index: cyclic.position(bus, layout, i) for i, f in enumerate(layout.fields)}
            for node_id, layout in DRIVE_TPDO1.items()
        }

    def process_data(self, index: int, subindex: int) -> int | None:
        """A controller process-data object of TPDO1/TPDO2 (0x2100-0x2103), or None."""
        return self._process.get((index, subindex))

    def target_torque(self, pulley: int) -> int:
        """The torque RPDO's target torque of pulley A (0) or B (1): 0x2106 sub 1/2, each drive's 0x6071."""
        return self._torque[pulley]

    def drive_object(self, node_id: int, index: int) -> int | None:
        """A drive's TPDO1 object (0x6064, 0x6077, 0x6041), or None."""
        return self._drive[node_id].get(index)


class FrameSlots:
    """One preallocated ``can.Message`` per cyclic PDO of a bus (and its SYNC); ``fill`` swaps the data in.

    The handle sent on must not keep the Message after ``send()`` returns, which holds for python-can's
    interfaces: ``virtual`` copies it to every receiver, the others serialise it.
    """

    def __init__(self, cyclic: CyclicPdos, bus: int) -> None:
        """Args:
        cyclic: the device's cyclic PDOs.
        bus: the bus's index.
        """
        self._cyclic = cyclic
        self._messages = {
            layout.cob_id: device_frame(layout.cob_id, bytes(layout.dlc)) for layout in CYCLIC_PDOS
        }
        self._spans = {layout.cob_id: cyclic.span(bus, layout) for layout in CYCLIC_PDOS}
        self._sync = device_frame(lay.SYNC_COB_ID, b"\x01")

    def fill(self, cob_id: int) -> can.Message:
        """The frame of a cyclic PDO holding the latest cycle's payload."""
        start, end = self._spans[cob_id]
        msg = self._messages[cob_id]
        msg.data = bytearray(self._cyclic.block[start:end])
        return msg

    def sync(self, counter: int) -> can.Message:
        """The SYNC frame with its counter (1..240)."""
        msg = self._sync
        msg.data = bytearray((counter,))
        return msg


class DeviceFrame(can.Message):
    """A ``can.Message`` whose deep copy (what a ``virtual`` bus gives each receiver) is a plain Message
    built with one constructor call, its data copied."""

    __slots__ = ()

    def __deepcopy__(self, memo: dict[int, Any] | None) -> can.Message:
        return can.Message(
            timestamp=self.timestamp,
            arbitration_id=self.arbitration_id,
            is_extended_id=self.is_extended_id,
            is_remote_frame=self.is_remote_frame,
            is_error_frame=self.is_error_frame,
            channel=self.channel,
            dlc=self.dlc,
            data=bytearray(self.data),
            is_fd=self.is_fd,
            is_rx=self.is_rx,
            bitrate_switch=self.bitrate_switch,
            error_state_indicator=self.error_state_indicator,
        )


def device_frame(cob_id: int, data: bytes) -> DeviceFrame:
    """A classical base-format data frame the device sends."""
    return DeviceFrame(arbitration_id=cob_id, data=data, is_extended_id=False, check=False)
