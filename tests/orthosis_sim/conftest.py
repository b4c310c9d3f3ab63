"""Fixtures of the simulated device tests: a device on fresh virtual channels and listeners on them."""

from __future__ import annotations

import uuid
from collections.abc import Callable, Iterator

import can
import pytest

from orthosis_sim import SimulatedDevice

Listen = Callable[[str], can.BusABC]


@pytest.fixture
def device() -> Iterator[SimulatedDevice]:
    """A device with the default session on two virtual channels of its own."""
    dev = SimulatedDevice.on_virtual_buses(f"test-{uuid.uuid4().hex[:10]}")
    try:
        yield dev
    finally:
        dev.close()


@pytest.fixture
def listen(device: SimulatedDevice) -> Iterator[Listen]:
    """Opens bus handles on the device's buses (by bus name); all are shut down afterwards."""
    handles: list[can.BusABC] = []

    def open_handle(bus: str) -> can.BusABC:
        handle = can.Bus(interface="virtual", channel=device.channel_of(bus))
        handles.append(handle)
        return handle

    try:
        yield open_handle
    finally:
        for handle in handles:
            handle.shutdown()
