"""The device's cyclic PDOs: each field from its telemetry column, the reference bytes, cheap frame copies."""

from __future__ import annotations

import copy

import can
import numpy as np
from conftest import Listen
from sim_helpers import drain

from cowalk import can_layout as lay
from cowalk.device import COLUMNS, LEFT, RIGHT, leg_column
from orthosis_sim import SimulatedDevice
from orthosis_sim.cyclic import CYCLIC_PDOS, CyclicPdos, FrameSlots, device_frame
from orthosis_sim.pdo import PdoEncoder


def field_value(row: np.ndarray, leg: int, name: str, statuswords: tuple[int, int]) -> float:
    """What a cyclic field carries, spelled out per field (not through ``source_column``)."""
    if name.endswith("_statusword"):
        return statuswords[1 if "pulley_b" in name else 0]
    if name.endswith("_target_torque"):
        return float(row[leg_column(leg, name.removesuffix("_target_torque") + "_torque_nm")])
    if name.endswith("_drive_velocity_rad_s"):
        return float(row[leg_column(leg, name.replace("_drive_velocity_", "_velocity_"))])
    return float(row[leg_column(leg, name)])


def test_each_bus_pdo_encodes_its_own_legs_columns_as_the_reference_encoder_does() -> None:
    rng = np.random.default_rng(3)
    cyclic = CyclicPdos([RIGHT, LEFT])
    for _ in range(20):
        row = rng.normal(0.0, 3.0, len(COLUMNS))
        row[rng.integers(len(COLUMNS))] = np.nan
        statuswords = [(0x0027, 0x0008), (0x000F, 0x0027)]
        cyclic.encode(row, [s for pair in statuswords for s in pair])
        for bus, leg in enumerate((RIGHT, LEFT)):
            for layout in CYCLIC_PDOS:
                values = [field_value(row, leg, f.name, statuswords[bus]) for f in layout.fields]
                start, end = cyclic.span(bus, layout)
                assert cyclic.block[start:end] == PdoEncoder(layout).encode(values), layout.name
                counts = [cyclic.counts[cyclic.position(bus, layout, i)] for i in range(len(layout.fields))]
                assert tuple(counts) == PdoEncoder(layout).counts(values)


def test_frame_slots_carry_the_latest_payloads_and_the_sync_counter() -> None:
    cyclic = CyclicPdos([RIGHT])
    slots = FrameSlots(cyclic, 0)
    cyclic.encode(np.linspace(-1.0, 1.0, len(COLUMNS)), [0x0027, 0x0027])
    msg = slots.fill(lay.CONTROLLER_TPDO2.cob_id)
    start, end = cyclic.span(0, lay.CONTROLLER_TPDO2)
    assert (msg.arbitration_id, bytes(msg.data), msg.dlc) == (0x281, cyclic.block[start:end], 8)
    assert bytes(slots.sync(240).data) == b"\xf0"


def test_a_device_frame_copies_to_a_plain_message_equal_to_pythons_deep_copy() -> None:
    frame = device_frame(0x182, bytes(range(8)))
    frame.timestamp, frame.channel = 12.5, "bus-right"
    plain = can.Message(
        timestamp=12.5, arbitration_id=0x182, data=bytes(range(8)), is_extended_id=False, channel="bus-right"
    )

    copied = copy.deepcopy(frame)

    assert type(copied) is can.Message
    assert copied.equals(copy.deepcopy(plain), timestamp_delta=None)
    assert copied.data is not frame.data and copied.data == frame.data


def test_listeners_receive_plain_messages_with_the_device_frames_contents(
    device: SimulatedDevice, listen: Listen
) -> None:
    handle = listen("left")
    device.run_cycles(3)
    frames = drain(handle)
    assert frames and all(type(m) is can.Message and not m.is_extended_id for m in frames)
    assert [m.data[0] for m in frames if m.arbitration_id == lay.SYNC_COB_ID] == [1, 2, 3]
