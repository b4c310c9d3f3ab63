"""Lock-step traffic of the simulated device on virtual buses: counts, ids, DLCs, schedules, values."""

from __future__ import annotations

import collections

import can
import numpy as np
from conftest import Listen
from sim_helpers import drain

from cowalk import can_layout as lay
from cowalk.device import LEFT, RIGHT, leg_column
from cowalk.simulator.orthosis import SimulatedOrthosis
from orthosis_sim import SimulatedDevice
from orthosis_sim.pdo import PdoEncoder, decode

N_CYCLES = 1000
ONE_KHZ = (lay.TORQUE_RPDO, lay.DRIVE_A_TPDO, lay.DRIVE_B_TPDO, lay.CONTROLLER_TPDO1, lay.CONTROLLER_TPDO2)


def split_by_sync(frames: list[can.Message]) -> list[list[can.Message]]:
    """Frames grouped per cycle: a group ends before the next cycle's SYNC (boot-up is in cycle 0)."""
    cycles: list[list[can.Message]] = [[]]
    synced = False
    for msg in frames:
        if msg.arbitration_id == lay.SYNC_COB_ID:
            if synced:
                cycles.append([])
            synced = True
        cycles[-1].append(msg)
    return cycles


def test_every_cycle_carries_one_sync_with_a_counter_wrapping_from_240_to_1(
    device: SimulatedDevice, listen: Listen
) -> None:
    right, left = listen("right"), listen("left")
    device.run_cycles(N_CYCLES)
    expected = [k % lay.SYNC_COUNTER_OVERFLOW + 1 for k in range(N_CYCLES)]
    for handle in (right, left):
        syncs = [m for m in drain(handle) if m.arbitration_id == lay.SYNC_COB_ID]
        assert [m.data[0] for m in syncs] == expected
        assert all(m.dlc == 1 for m in syncs)


def test_each_1khz_pdo_comes_exactly_once_per_cycle_with_its_layout_dlc(
    device: SimulatedDevice, listen: Listen
) -> None:
    handles = {"right": listen("right"), "left": listen("left")}
    device.run_cycles(N_CYCLES)
    for handle in handles.values():
        frames = drain(handle)
        counts = collections.Counter(m.arbitration_id for m in frames)
        for layout in ONE_KHZ:
            assert counts[layout.cob_id] == N_CYCLES, layout.name
            assert {m.dlc for m in frames if m.arbitration_id == layout.cob_id} == {layout.dlc}
        assert all(len(cycle) >= 1 + len(ONE_KHZ) for cycle in split_by_sync(frames))


def test_gait_state_goes_every_10_ms_and_on_a_stance_change_at_once_or_after_a_full_slot(
    device: SimulatedDevice, listen: Listen
) -> None:
    handle = listen("right")
    device.run_cycles(3 * N_CYCLES)
    twin = SimulatedOrthosis().run(3 * N_CYCLES)
    stance = twin.samples[:, [leg_column(RIGHT, "stance"), leg_column(LEFT, "stance")]] > 0.5
    flags = stance[:, 0] * lay.STATE_STANCE_RIGHT + stance[:, 1] * lay.STATE_STANCE_LEFT
    changed = np.concatenate([[True], flags[1:] != flags[:-1]])
    # Slots 2 and 5 of each 10 cycles carry the applied settings and the drives' velocity: a stance change
    # there waits one cycle (the bus moves 1,000 bits per cycle).
    full_slots = {2, 5}
    expected_cycles, last_sent = [], -1
    for k in range(3 * N_CYCLES):
        if k % 10 == 0 or (flags[k] != last_sent and k % 10 not in full_slots):
            expected_cycles.append(k)
            last_sent = flags[k]
    assert np.count_nonzero(changed[1:]) >= 4  # the run holds stance changes
    cycles = split_by_sync(drain(handle))
    seen = [
        k
        for k, cycle in enumerate(cycles)
        if any(m.arbitration_id == lay.CONTROLLER_TPDO3.cob_id for m in cycle)
    ]
    assert seen == expected_cycles
    for k in seen:
        (msg,) = [m for m in cycles[k] if m.arbitration_id == lay.CONTROLLER_TPDO3.cob_id]
        state = decode(lay.CONTROLLER_TPDO3, bytes(msg.data))[3]
        assert int(state) & 0x03 == flags[k]


def test_heartbeats_come_every_100_ms_of_simulated_time_after_the_boot_up_each_node_in_its_own_cycle(
    device: SimulatedDevice, listen: Listen
) -> None:
    handle = listen("left")
    device.run_cycles(N_CYCLES)
    cycles = split_by_sync(drain(handle))
    boot = [m for m in cycles[0] if m.arbitration_id in (0x701, 0x702, 0x703) and m.data[0] == 0]
    assert len(boot) == 3
    # Node 1 in cycle 1 of each 100, node 2 in cycle 3, node 3 in cycle 7: never two in one cycle, and none
    # in the gait state's (0), the applied settings' (2) or the drive velocity's (5) slots.
    for node_id, first in ((1, 1), (2, 3), (3, 7)):
        beats = [
            k
            for k, cycle in enumerate(cycles)
            for m in cycle
            if m.arbitration_id == lay.HEARTBEAT_BASE + node_id and m.data[0] == 0x05
        ]
        assert beats == list(range(first, N_CYCLES, 100))


def test_decoded_pdos_match_the_simulator_telemetry_within_the_wire_resolution(
    device: SimulatedDevice, listen: Listen
) -> None:
    handle = listen("left")
    device.run_cycles(N_CYCLES)
    twin = SimulatedOrthosis().run(N_CYCLES)
    frames = drain(handle)
    for layout in (lay.CONTROLLER_TPDO1, lay.CONTROLLER_TPDO2, lay.DRIVE_A_TPDO, lay.DRIVE_B_TPDO):
        wire = np.array([decode(layout, bytes(m.data)) for m in frames if m.arbitration_id == layout.cob_id])
        for j, field in enumerate(layout.fields):
            if field.scale == 0.0:
                assert set(wire[:, j]) == {0x0027}  # statusword: operation enabled (CiA 402)
                continue
            truth = twin.samples[:, leg_column(LEFT, field.name)]
            assert np.max(np.abs(wire[:, j] - truth)) <= 0.5 * field.scale * (1 + 1e-9), field.name
    torques = np.array([decode(lay.TORQUE_RPDO, bytes(m.data)) for m in frames if m.arbitration_id == 0x201])
    for j, pulley in enumerate(("a", "b")):
        truth = twin.samples[:, leg_column(LEFT, f"pulley_{pulley}_torque_nm")]
        assert np.max(np.abs(torques[:, j] - truth)) <= 0.5 * lay.PULLEY_NM_PER_PERMILLE * (1 + 1e-9)


def test_each_drive_sends_its_velocity_by_tpdo2_every_10th_sync_from_counter_6(
    device: SimulatedDevice, listen: Listen
) -> None:
    handle = listen("right")
    device.run_cycles(N_CYCLES)
    twin = SimulatedOrthosis().run(N_CYCLES)
    cycles = split_by_sync(drain(handle))
    for tpdo2, pulley in ((lay.DRIVE_A_TPDO2, "a"), (lay.DRIVE_B_TPDO2, "b")):
        sent = [(k, m) for k, cycle in enumerate(cycles) for m in cycle if m.arbitration_id == tpdo2.cob_id]
        assert [k for k, _ in sent] == list(range(5, N_CYCLES, 10))
        assert {cycles[k][0].data[0] % 10 for k, _ in sent} == {lay.DRIVE_TPDO2_SYNC_START}
        assert {m.dlc for _, m in sent} == {4}
        truth = twin.samples[[k for k, _ in sent], leg_column(RIGHT, f"pulley_{pulley}_velocity_rad_s")]
        wire = np.array([decode(tpdo2, bytes(m.data))[0] for _, m in sent])
        assert np.max(np.abs(truth)) > 1.0  # the pulleys move
        assert np.max(np.abs(wire - truth)) <= 0.5 * lay.PULLEY_RAD_S_PER_COUNT * (1 + 1e-9)


def test_applied_settings_go_every_100_ms_in_cycle_2_and_in_the_next_slot_2_when_walking_stops(
    device: SimulatedDevice, listen: Listen
) -> None:
    handle = listen("right")
    device.run_cycles(250)
    device.request_walking(False)
    device.run_cycles(50)
    cycles = split_by_sync(drain(handle))
    sent = {
        k: decode(lay.CONTROLLER_TPDO4, bytes(m.data))
        for k, cycle in enumerate(cycles)
        for m in cycle
        if m.arbitration_id == lay.CONTROLLER_TPDO4.cob_id
    }
    assert [k for k in sent if k < 250] == [2, 102, 202]
    after = [k for k in sent if k >= 250]
    assert after[0] == 252  # the change goes out in the next cycle of slot 2, not at the next 100 ms
    assert sent[252][3] == 0.0 and sent[202][3] == 1.0


def test_the_applied_settings_follow_the_simulator_in_every_cycle_through_ramps_and_a_link_loss(
    device: SimulatedDevice, listen: Listen
) -> None:
    bridge = listen("right")
    tpdo4 = PdoEncoder(lay.CONTROLLER_TPDO4)
    changes = {  # ramps that are over before the link is lost, so the stop changes walking alone
        100: lambda: device.request_assistance(0, 900),
        150: lambda: device.request_gait_period(1200),
        600: lambda: device.request_assistance(1, 950),
    }
    seen = set()
    for k in range(4500):
        if k in changes:
            changes[k]()
        if k < 2000 and k % 100 == 0:  # the bridge's heartbeat, then silence: stop at the stride's end
            bridge.send(can.Message(arbitration_id=0x710, data=b"\x05", is_extended_id=False))
        device.cycle()
        a = device.orthosis.applied_settings()
        values = (a.assistance_right, a.assistance_left, a.gait_period_s, float(a.walking), a.amplitude_scale)
        assert device.applied_counts() == tpdo4.counts(values), k
        seen.add(device.applied_counts())
    drain(bridge)
    assert device.orthosis.applied_settings().walking is False
    assert len(seen) > 100  # the ramps were followed, not a few steps
