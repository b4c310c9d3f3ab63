"""The device's real traffic per SYNC cycle stays within the 1,000 bits a 1 Mbit/s bus moves in 1 ms."""

from __future__ import annotations

import can
from conftest import Listen
from sim_helpers import drain

from cowalk import can_layout as lay
from orthosis_sim import SimulatedDevice

N_CYCLES = 4000
CYCLE_BITS = 1_000_000 // 1000


def frame_bits(msg: can.Message) -> int:
    """Worst-case bits of a classical base frame (ISO 11898-1 fields; stuff bit per 4 after the first 5)."""
    stuffable = 34 + 8 * msg.dlc  # SOF, identifier, RTR, IDE, r0, DLC, data, CRC
    return stuffable + 13 + (stuffable - 1) // 4  # + CRC delimiter, ACK, EOF, intermission


def cycles_of(frames: list[can.Message]) -> list[list[can.Message]]:
    """Frames from each SYNC to the next (what went before the first SYNC, the boot-up, is left out)."""
    cycles: list[list[can.Message]] = []
    for msg in frames:
        if msg.arbitration_id == lay.SYNC_COB_ID:
            cycles.append([])
        if cycles:
            cycles[-1].append(msg)
    return cycles


def test_every_cycle_of_a_walk_with_setting_changes_fits_the_bus_budget(
    device: SimulatedDevice, listen: Listen
) -> None:
    taps = {bus: listen(bus) for bus in ("right", "left")}
    bridge = {bus: listen(bus) for bus in ("right", "left")}
    taps_frames: dict[str, list[can.Message]] = {bus: [] for bus in taps}
    changes = {500: lambda: device.request_assistance(0, 700), 1500: lambda: device.request_gait_period(1200)}
    for k in range(N_CYCLES):
        if k in changes:
            changes[k]()
        if k % 100 == (7 * (k // 100)) % 100:  # the bridge's heartbeat, drifting through every cycle offset
            for handle in bridge.values():
                handle.send(can.Message(arbitration_id=0x710, data=b"\x05", is_extended_id=False))
        device.cycle()
        if k % 500 == 0:
            for bus, handle in taps.items():
                taps_frames[bus] += drain(handle)
    for bus, handle in taps.items():
        taps_frames[bus] += drain(handle)

    for bus, frames in taps_frames.items():
        cycles = cycles_of(frames)
        bits = [sum(frame_bits(m) for m in cycle) for cycle in cycles]
        gait_events = [
            k for k, c in enumerate(cycles) if k % 10 and any(m.arbitration_id == 0x381 for m in c)
        ]
        settings_events = [
            k for k, c in enumerate(cycles) if k % 100 != 2 and any(m.arbitration_id == 0x481 for m in c)
        ]
        bridge_beats = {k % 100 for k, c in enumerate(cycles) if any(m.arbitration_id == 0x710 for m in c)}

        assert len(cycles) == N_CYCLES, bus
        assert max(bits) <= CYCLE_BITS, (bus, max(bits), bits.index(max(bits)))
        assert all(b <= lay.cycle_load(k).bits for k, b in enumerate(bits)), bus
        assert len(gait_events) >= 4 and len(settings_events) >= 4, bus  # the events did happen
        assert len(bridge_beats) >= 30, bus
