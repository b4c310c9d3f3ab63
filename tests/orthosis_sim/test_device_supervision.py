"""The device's own supervision: the bridge's heartbeat, drive over-temperature and the fault reset."""

from __future__ import annotations

import can
import numpy as np
from conftest import Listen
from sim_helpers import drain, emcy_codes, sdo_download_lockstep

from cowalk import can_layout as lay
from orthosis_sim import SimulatedDevice
from orthosis_sim.dictionary import ABORT_DEVICE_STATE
from orthosis_sim.pdo import decode

BRIDGE_HEARTBEAT = can.Message(
    arbitration_id=lay.HEARTBEAT_BASE + lay.BRIDGE_NODE_ID, data=b"\x05", is_extended_id=False
)
TORQUE_RATE_LIMIT_NM_PER_CYCLE = 2.0
"""AssistanceRamp default: 2000 N·m/s for 1 ms."""


def pulley_torques(frames: list[can.Message], layout: lay.PdoLayout) -> np.ndarray:
    return np.array([decode(layout, bytes(m.data))[1] for m in frames if m.arbitration_id == layout.cob_id])


def test_bridge_heartbeat_loss_gives_one_emcy_keeps_settings_and_stops_after_the_stride_smoothly(
    device: SimulatedDevice, listen: Listen
) -> None:
    bridge, watch = listen("right"), listen("right")
    for _ in range(5):
        bridge.send(BRIDGE_HEARTBEAT)
        device.run_cycles(100)
    last_heard = 400  # the heartbeat sent before cycle 400 is read in cycle 400
    before = device.orthosis.applied_settings()
    emcy_cycle = None
    frames: list[can.Message] = []
    while device.cycle_count < 4500:
        device.cycle()
        new = drain(watch)
        frames += new
        if emcy_cycle is None and lay.EMCY_HEARTBEAT_LOST in emcy_codes(new, 1):
            emcy_cycle = device.cycle_count - 1
    assert emcy_cycle is not None
    assert 250 <= emcy_cycle - last_heard <= 350
    assert emcy_codes(frames, 1) == [lay.EMCY_HEARTBEAT_LOST]
    assert sdo_download_lockstep(device, bridge, lay.OBJ_ASSISTANCE, 1, b"\x00\x00") == ABORT_DEVICE_STATE
    after = device.orthosis.applied_settings()
    assert (after.assistance_right, after.assistance_left, after.gait_period_s) == (
        before.assistance_right,
        before.assistance_left,
        before.gait_period_s,
    )
    assert after.walking is False and after.amplitude_scale < 0.05
    walking = [decode(lay.CONTROLLER_TPDO4, bytes(m.data))[3] for m in frames if m.arbitration_id == 0x481]
    assert walking[0] == 1.0 and walking[-1] == 0.0
    for layout in (lay.DRIVE_A_TPDO, lay.DRIVE_B_TPDO):
        steps = np.abs(np.diff(pulley_torques(frames, layout)))
        assert steps.max() <= TORQUE_RATE_LIMIT_NM_PER_CYCLE + 2 * lay.PULLEY_NM_PER_PERMILLE
    bridge.send(BRIDGE_HEARTBEAT)
    device.run_cycles(2)
    assert emcy_codes(drain(watch), 1) == [0x0000]
    assert sdo_download_lockstep(device, bridge, lay.OBJ_ASSISTANCE, 1, b"\x00\x00") == 0


def test_no_heartbeat_loss_is_reported_before_the_bridge_was_ever_heard(
    device: SimulatedDevice, listen: Listen
) -> None:
    watch = listen("left")
    device.run_cycles(1000)
    assert emcy_codes(drain(watch), 1) == []


def test_drive_over_temperature_ramps_its_torque_to_zero_and_latches_until_a_reset_after_the_cause(
    device: SimulatedDevice, listen: Listen
) -> None:
    client, watch = listen("left"), listen("left")
    device.run_cycles(300)
    drain(watch)
    device.faults.drive_over_temperature("left", lay.DRIVE_B_NODE_ID)
    device.run_cycles(150)
    frames = drain(watch)
    assert emcy_codes(frames, lay.DRIVE_B_NODE_ID) == [lay.EMCY_DRIVE_OVER_TEMPERATURE]
    status = [decode(lay.DRIVE_B_TPDO, bytes(m.data))[2] for m in frames if m.arbitration_id == 0x183]
    assert status[0] == 0x000F and status[-1] == 0x0008  # CiA 402: fault reaction active, then fault
    torques = pulley_torques(frames, lay.DRIVE_B_TPDO)
    assert torques[-40:].tolist() == [0.0] * 40
    assert np.abs(np.diff(torques)).max() <= TORQUE_RATE_LIMIT_NM_PER_CYCLE
    commanded = [decode(lay.TORQUE_RPDO, bytes(m.data))[1] for m in frames if m.arbitration_id == 0x201]
    assert commanded[-1] == 0.0
    assert pulley_torques(frames, lay.DRIVE_A_TPDO)[-1] != 0.0  # the other drive goes on

    assert sdo_download_lockstep(device, client, lay.OBJ_FAULT_RESET, 0, b"\x01") == ABORT_DEVICE_STATE
    device.faults.drive_over_temperature("left", lay.DRIVE_B_NODE_ID, hot=False)
    device.run_cycles(50)
    frames = drain(watch)
    assert {decode(lay.DRIVE_B_TPDO, bytes(m.data))[2] for m in frames if m.arbitration_id == 0x183} == {
        0x0008
    }
    assert sdo_download_lockstep(device, client, lay.OBJ_FAULT_RESET, 0, b"\x01") == 0
    device.run_cycles(150)
    frames = drain(watch)
    assert emcy_codes(frames, lay.DRIVE_B_NODE_ID) == [0x0000]
    torques = pulley_torques(frames, lay.DRIVE_B_TPDO)
    assert np.abs(np.diff(torques)).max() <= TORQUE_RATE_LIMIT_NM_PER_CYCLE
    assert torques[-1] != 0.0
    status = [decode(lay.DRIVE_B_TPDO, bytes(m.data))[2] for m in frames if m.arbitration_id == 0x183]
    assert status[-1] == 0x0027
