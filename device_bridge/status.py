"""Measured bus load over a sliding window, and the bridge's status snapshot."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

from cowalk.can_layout import BITRATE_BIT_S, BUS_LOAD_LIMIT, frame_bits_worst_case
from device_bridge.alarms import Alarm
from device_bridge.heartbeat import NodeState

LOAD_WINDOW_S = 1.0
"""Bus load and frame rate are measured over this sliding window, in s."""
_BINS = 100
_BIN_S = LOAD_WINDOW_S / _BINS
_FRAME_BITS = tuple(frame_bits_worst_case(n) for n in range(9))


class BusLoadMeter:
    """Frames and worst-case bits of one bus over the last ``LOAD_WINDOW_S`` (10 ms bins).

    Bits use the same worst-case formula as the computed budget (``frame_bits_worst_case``), so the two
    compare directly.
    """

    def __init__(self) -> None:
        self._bin_id = [-1] * _BINS
        self._frames = [0] * _BINS
        self._bits = [0] * _BINS

    def add(self, now_s: float, data_bytes: int) -> None:
        """Count one frame of ``data_bytes`` received at ``now_s`` (s)."""
        b = math.floor(now_s / _BIN_S)
        slot = b % _BINS
        if self._bin_id[slot] != b:
            self._bin_id[slot] = b
            self._frames[slot] = 0
            self._bits[slot] = 0
        self._frames[slot] += 1
        self._bits[slot] += _FRAME_BITS[data_bytes if data_bytes <= 8 else 8]

    def rates(self, now_s: float) -> tuple[float, float]:
        """``(frames_per_s, bits_per_s)`` over the last window of whole bins before ``now_s``."""
        current = math.floor(now_s / _BIN_S)
        frames = bits = 0
        for slot in range(_BINS):
            if current - _BINS <= self._bin_id[slot] < current:
                frames += self._frames[slot]
                bits += self._bits[slot]
        return frames / LOAD_WINDOW_S, bits / LOAD_WINDOW_S


@dataclass(frozen=True)
class BusStatus:
    """One bus.

    Attributes:
        name: ``right`` or ``left``.
        frames_per_s: measured over the last second.
        bits_per_s: measured worst-case bits per second.
        load_fraction: measured share of the bit rate (worst-case stuffing).
        computed_frames_per_s: the layout's budget.
        computed_load_fraction: the layout's budget share of the bit rate.
        frames_total: frames received since the start.
        malformed_total: malformed frames since the start.
        lost_syncs: SYNC cycles missed (counter gaps).
    """

    name: str
    frames_per_s: float
    bits_per_s: float
    load_fraction: float
    computed_frames_per_s: float
    computed_load_fraction: float
    frames_total: int
    malformed_total: int
    lost_syncs: int


@dataclass(frozen=True)
class NodeStatus:
    """One node on one bus: its state and since when (bridge clock, s)."""

    bus: str
    node: int
    state: NodeState
    since_s: float | None


@dataclass(frozen=True)
class BridgeStatus:
    """A snapshot of the bridge.

    Attributes:
        time_s: bridge clock of the snapshot, in s.
        buses: per-bus figures.
        nodes: every consumed node's state.
        alarms: active alarms, oldest first.
        malformed: malformed frames per kind over both buses.
        lost_syncs: SYNC cycles lost over both buses.
        samples_written: decoded samples since the start.
        overrun_rows: samples overwritten before they were drained.
        latest: the newest sample by column name (NaN = not measured), or None.
        load_limit: the budget's ceiling share of the bit rate.
    """

    time_s: float
    buses: tuple[BusStatus, ...]
    nodes: tuple[NodeStatus, ...]
    alarms: tuple[Alarm, ...]
    malformed: dict[str, int]
    lost_syncs: int
    samples_written: int
    overrun_rows: int
    latest: dict[str, float] | None
    load_limit: float = BUS_LOAD_LIMIT
    bitrate_bit_s: int = BITRATE_BIT_S

    def line(self) -> str:
        """One status line: frames/s and load per bus, node states, alarms, lost SYNCs."""
        buses = " ".join(
            f"{b.name} {b.frames_per_s:5.0f} fr/s {100 * b.load_fraction:4.1f}%" for b in self.buses
        )
        states: dict[str, list[str]] = {}
        for n in self.nodes:
            states.setdefault(n.state.value, []).append(f"{n.bus[0]}{n.node}")
        nodes = " ".join(f"{state}:{','.join(ids)}" for state, ids in states.items())
        malformed = sum(self.malformed.values())
        return (
            f"{buses} | nodes {nodes} | alarms {len(self.alarms)} | lost SYNC {self.lost_syncs}"
            f" | malformed {malformed}"
        )

    def as_dict(self) -> dict[str, Any]:
        """A JSON-ready dict (enums as their values; NaN samples as None)."""
        out = asdict(self)
        out["nodes"] = [{**asdict(n), "state": n.state.value} for n in self.nodes]
        out["alarms"] = [
            {**asdict(a), "source": a.source.value, "manufacturer": a.manufacturer.hex()} for a in self.alarms
        ]
        if self.latest is not None:
            out["latest"] = {k: (None if math.isnan(v) else v) for k, v in self.latest.items()}
        return out
