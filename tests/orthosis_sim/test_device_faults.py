"""Injected faults seen from the bus: silenced nodes, dropped buses, corrupted frames."""

from __future__ import annotations

import collections

from conftest import Listen
from sim_helpers import drain

from cowalk import can_layout as lay
from orthosis_sim import SimulatedDevice

KNOWN_DLC = {p.cob_id: p.dlc for p in lay.BUS_PDOS} | {lay.SYNC_COB_ID: 1}


def test_a_silenced_drive_sends_nothing_not_even_its_heartbeat(
    device: SimulatedDevice, listen: Listen
) -> None:
    right, left = listen("right"), listen("left")
    device.faults.silence_node(lay.DRIVE_A_NODE_ID, bus="right")
    device.run_cycles(300)
    ids = collections.Counter(m.arbitration_id for m in drain(right))
    assert ids[0x182] == ids[0x702] == 0
    assert ids[0x183] == 300 and ids[0x703] == 4  # boot-up, heartbeats in cycles 7, 107, 207
    assert collections.Counter(m.arbitration_id for m in drain(left))[0x182] == 300
    device.faults.silence_node(lay.DRIVE_A_NODE_ID, bus="right", silent=False)
    device.run_cycles(10)
    assert collections.Counter(m.arbitration_id for m in drain(right))[0x182] == 10


def test_a_silenced_drive_sends_no_velocity_and_the_other_goes_on(
    device: SimulatedDevice, listen: Listen
) -> None:
    handle = listen("left")
    device.faults.silence_node(lay.DRIVE_B_NODE_ID, bus="left")
    device.run_cycles(100)
    ids = collections.Counter(m.arbitration_id for m in drain(handle))
    assert (ids[lay.DRIVE_A_TPDO2.cob_id], ids[lay.DRIVE_B_TPDO2.cob_id]) == (10, 0)


def test_a_silenced_controller_takes_sync_and_its_pdos_with_it(
    device: SimulatedDevice, listen: Listen
) -> None:
    right = listen("right")
    device.faults.silence_node(lay.CONTROLLER_NODE_ID)
    device.run_cycles(200)
    ids = {m.arbitration_id for m in drain(right)}
    assert ids.isdisjoint({0x080, 0x181, 0x201, 0x281, 0x381, 0x481, 0x701})
    assert {0x182, 0x183, 0x282, 0x283} <= ids  # the drives go on, velocity TPDO2 included


def test_a_dropped_bus_carries_nothing_while_the_other_goes_on(
    device: SimulatedDevice, listen: Listen
) -> None:
    right, left = listen("right"), listen("left")
    device.faults.drop_bus("left")
    device.run_cycles(200)
    assert drain(left) == []
    assert len(drain(right)) >= 200 * 6
    device.faults.drop_bus("left", dropped=False)
    device.run_cycles(1)
    assert [m.data[0] for m in drain(left) if m.arbitration_id == lay.SYNC_COB_ID] == [
        200 % lay.SYNC_COUNTER_OVERFLOW + 1
    ]


def test_corrupted_frames_appear_at_the_configured_rate_and_are_visible_on_the_wire(
    device: SimulatedDevice, listen: Listen
) -> None:
    right = listen("right")
    device.faults.corrupt_frames(0.1, seed=7, bus="right")
    device.run_cycles(1000)
    frames = drain(right)
    faults = device.faults.buses["right"]
    corrupted = sum(faults.frames_corrupted.values())
    assert faults.frames_sent == len(frames)
    assert 0.08 <= corrupted / len(frames) <= 0.12
    known = {lay.SYNC_COB_ID} | {p.cob_id for p in lay.BUS_PDOS} | {0x000, 0x701, 0x702, 0x703}
    unknown = [m for m in frames if m.arbitration_id not in known]
    assert len(unknown) == faults.frames_corrupted["cob_id"] > 0
    wrong_dlc = [m for m in frames if m.arbitration_id in KNOWN_DLC and m.dlc != KNOWN_DLC[m.arbitration_id]]
    heartbeat_dlc = [m for m in frames if m.arbitration_id in (0x701, 0x702, 0x703) and m.dlc != 1]
    assert len(wrong_dlc) + len(heartbeat_dlc) == faults.frames_corrupted["dlc"] > 0
    assert faults.frames_corrupted["garbage"] > 0


def test_corruption_is_reproducible_for_a_seed(listen: Listen, device: SimulatedDevice) -> None:
    other = SimulatedDevice.on_virtual_buses(device.channel_of("right") + "-twin")
    try:
        for dev in (device, other):
            dev.faults.corrupt_frames(0.2, seed=3)
            dev.run_cycles(200)
        assert device.faults.buses["left"].frames_corrupted == other.faults.buses["left"].frames_corrupted
    finally:
        other.close()
