"""Helpers of the simulated device tests: reading frames and scripted SDO exchanges as exact bytes."""

from __future__ import annotations

import struct

import can

from cowalk import can_layout as lay
from orthosis_sim import SimulatedDevice


def drain(handle: can.BusABC) -> list[can.Message]:
    """Every frame waiting on a handle."""
    frames = []
    while (msg := handle.recv(0.0)) is not None:
        frames.append(msg)
    return frames


def emcy_codes(frames: list[can.Message], node_id: int) -> list[int]:
    """EMCY error codes a node sent, in order."""
    cob_id = lay.EMCY_BASE + node_id
    return [struct.unpack_from("<H", f.data)[0] for f in frames if f.arbitration_id == cob_id]


def sdo_download_lockstep(
    device: SimulatedDevice, client: can.BusABC, index: int, subindex: int, data: bytes, node_id: int = 1
) -> int:
    """One expedited SDO download as exact bytes (CiA 301), answered in the next cycle; 0 or the abort code.

    ``client`` must be the only handle the response is read from; other frames on it are discarded.
    """
    command = 0x23 | ((4 - len(data)) << 2)  # initiate download, expedited, size indicated
    request = struct.pack("<BHB", command, index, subindex) + data.ljust(4, b"\x00")
    client.send(can.Message(arbitration_id=lay.SDO_RX_BASE + node_id, data=request, is_extended_id=False))
    device.cycle()
    for msg in drain(client):
        if msg.arbitration_id == lay.SDO_TX_BASE + node_id:
            assert struct.unpack_from("<HB", msg.data, 1) == (index, subindex)
            if msg.data[0] == 0x80:
                return int(struct.unpack_from("<I", msg.data, 4)[0])
            assert msg.data[0] == 0x60
            return 0
    raise AssertionError("no SDO response within one cycle")
