"""Supervision on the device side: the bridge's heartbeat as the controller consumes it, and drive faults."""

from __future__ import annotations

import enum
import logging

logger = logging.getLogger(__name__)

DRIVE_TORQUE_RAMP_CYCLES = 100
"""A faulted drive's torque goes to zero linearly over 100 ms (and back after a reset): never a step."""


class ConsumerEvent(enum.Enum):
    """What a heartbeat consumer saw in a cycle."""

    NONE = enum.auto()
    LOST = enum.auto()
    RECOVERED = enum.auto()


class HeartbeatConsumer:
    """CiA 301 heartbeat consumer (0x1016) in cycles: armed by the first heartbeat, lost after the timeout."""

    def __init__(self, timeout_cycles: int) -> None:
        """Args:
        timeout_cycles: consumer heartbeat time in control cycles (1 ms each).
        """
        self.timeout_cycles = timeout_cycles
        self.armed = False
        self.lost = False
        self.last_heard_cycle = 0
        self.heartbeats = 0
        self._heard = False

    def on_heartbeat(self, can_id: int, data: bytearray, timestamp: float) -> None:
        """canopen subscriber for the producer's COB-ID (runs in the device's poll)."""
        self._heard = True
        self.heartbeats += 1

    def update(self, cycle: int) -> ConsumerEvent:
        """Account for cycle ``cycle``; LOST once when the timeout passes, RECOVERED on the next heartbeat."""
        if self._heard:
            self._heard = False
            self.armed = True
            self.last_heard_cycle = cycle
            if self.lost:
                self.lost = False
                return ConsumerEvent.RECOVERED
            return ConsumerEvent.NONE
        if self.armed and not self.lost and cycle - self.last_heard_cycle > self.timeout_cycles:
            self.lost = True
            return ConsumerEvent.LOST
        return ConsumerEvent.NONE


class DriveState(enum.Enum):
    """The CiA 402 states the simulated drives go through, with their statusword (CiA 402 §6.3.2)."""

    OPERATION_ENABLED = 0x0027
    FAULT_REACTION_ACTIVE = 0x000F
    FAULT = 0x0008


class DriveFault:
    """One drive's fault state and the ramp of its torque.

    Attributes:
        state: the CiA 402 state.
        torque_factor: share of the commanded torque the drive gives, 0..1.
    """

    def __init__(self) -> None:
        """A drive in operation enabled at full torque."""
        self.state = DriveState.OPERATION_ENABLED
        self.torque_factor = 1.0

    @property
    def statusword(self) -> int:
        """CiA 402 0x6041."""
        return self.state.value

    @property
    def faulted(self) -> bool:
        """True from the fault until its reset."""
        return self.state is not DriveState.OPERATION_ENABLED

    def update(self, hot: bool) -> bool:
        """Advance one cycle; True in the cycle the fault starts (the drive sends its EMCY then)."""
        step = 1.0 / DRIVE_TORQUE_RAMP_CYCLES
        if self.state is DriveState.OPERATION_ENABLED:
            if hot:
                self.state = DriveState.FAULT_REACTION_ACTIVE
                return True
            self.torque_factor = min(1.0, self.torque_factor + step)
        elif self.state is DriveState.FAULT_REACTION_ACTIVE:
            # CiA 402: the fault reaction (here: torque ramped to zero) ends in FAULT.
            self.torque_factor = max(0.0, self.torque_factor - step)
            if self.torque_factor == 0.0:
                self.state = DriveState.FAULT
        return False

    def reset(self) -> bool:
        """Fault reset and re-enable (the controller, as NMT master, runs the CiA 402 sequence).

        Returns:
            True if the drive was in a fault; its torque then ramps back up.
        """
        if not self.faulted:
            return False
        self.state = DriveState.OPERATION_ENABLED
        return True
