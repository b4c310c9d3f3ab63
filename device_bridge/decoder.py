"""Decode the orthosis's SYNC and PDO frames into 1 kHz telemetry samples in preallocated buffers.

One sample per SYNC cycle, in the shared layout ``cowalk.device.COLUMNS`` followed by the
bridge's own columns (``BRIDGE_COLUMNS``). Each bus's SYNC closes that bus's row of the previous cycle
and opens the next; both buses' rows of one cycle (same SYNC counter) are one sample. A sample is handed
on (committed to the ring buffer) when every live bus has closed it; a bus more than ``skew_limit_cycles``
behind the other counts as silent, so one dead bus delays the samples by at most that many cycles and
leaves its leg's columns NaN. A bus that (re)joins after being silent is placed by its SYNC counter in
the cycle nearest the other bus's (its silent cycles are not counted as lost SYNCs: the heartbeat
consumer reports that bus's nodes instead).

Cyclic PDOs are written as raw counts into a small staging area and scaled to SI units once per sample
(one vector multiply). The controller's state PDOs (``HELD_PDOS``: gait state at 100 Hz, applied settings
at 10 Hz) fill their columns until the next update. Pulley and joint speeds are differences of consecutive
positions over the cycles between them (the 1 kHz PDOs carry no velocity); the joint encoders' 1e-4 rad
resolution makes the joint speed step in 0.1 rad/s. The drives' own velocity (TPDO2, every 10th SYNC) goes
to its own ``pulley_*_drive_velocity_rad_s`` columns in the rows of the cycles that carry it and is NaN in
the others (a measurement, not held; see ``cowalk.can_layout``). ``wearer_*`` columns are simulation truth
and stay NaN.

Nothing the receive path creates outlives the frame: no per-frame Python objects are kept.
"""

from __future__ import annotations

import logging
import math
import struct
from collections.abc import Callable

import numpy as np
import numpy.typing as npt

from cowalk.can_layout import (
    BUS_PDOS,
    CONTROLLER_TPDO3,
    CONTROLLER_TPDO4,
    CYCLE_HZ,
    STATE_STANCE_LEFT,
    STATE_STANCE_RIGHT,
    SYNC_COB_ID,
    SYNC_COUNTER_OVERFLOW,
    PdoLayout,
)
from cowalk.device import COLUMNS, GLOBAL_COLUMNS, LEGS
from device_bridge.traffic import FrameKind, FrameTally

logger = logging.getLogger(__name__)

BRIDGE_COLUMNS: tuple[str, ...] = (
    "cycle",
    "sync_counter",
    "receive_time_s",
    "buses_present",
    "gait_state",
    "stride_count",
    "walking",
    *(
        f"{leg}_{name}"
        for leg in LEGS
        for name in (
            "pulley_a_statusword",
            "pulley_b_statusword",
            "pulley_a_target_torque_nm",
            "pulley_b_target_torque_nm",
            "pulley_a_drive_velocity_rad_s",
            "pulley_b_drive_velocity_rad_s",
        )
    ),
)
"""Columns the bridge adds: ``cycle`` (SYNC cycles since the first, lost ones included),
``sync_counter`` (1..240), ``receive_time_s`` (bridge clock when the cycle's first SYNC was processed,
in s), ``buses_present`` (bit 0 right, bit 1 left: which buses' SYNC opened this cycle), the raw gait
state bits and stride count (controller TPDO3), ``walking`` (applied, TPDO4), the drives' statuswords
(raw), the controller's target torques to the drives (N·m at the pulley, torque RPDO) and the drives' own
velocity actual value (rad/s at the pulley, drive TPDO2: NaN in the cycles that do not carry it)."""
SAMPLE_COLUMNS: tuple[str, ...] = COLUMNS + BRIDGE_COLUMNS
"""One decoded sample: the shared telemetry columns, then ``BRIDGE_COLUMNS``."""
SAMPLE_INDEX: dict[str, int] = {name: i for i, name in enumerate(SAMPLE_COLUMNS)}
N_SAMPLE_COLUMNS = len(SAMPLE_COLUMNS)

DEFAULT_CAPACITY_ROWS = 8192
"""Ring buffer length in samples (8.2 s at 1 kHz)."""
DEFAULT_SKEW_LIMIT_CYCLES = 50
"""A bus this many cycles behind the other is treated as silent (50 ms)."""
_STAGING_ROWS = 128  # power of two > 2 × the skew limit: open cycles never collide
_SPEED_SOURCES = ("hip_angle_rad", "knee_angle_rad", "pulley_a_angle_rad", "pulley_b_angle_rad")
HELD_PDOS: tuple[PdoLayout, ...] = (CONTROLLER_TPDO3, CONTROLLER_TPDO4)
"""Device state at a lower rate: its columns keep the last value until the next update. Every other PDO,
whatever its rate, sets its columns only in the row of the cycle it arrives in."""

Route = tuple[Callable[[bytes | bytearray], tuple[int, ...]] | None, int, tuple[int, ...], int, bool]
"""(unpack_from, dlc, columns, bit of the PDO within a cycle, held: one of ``HELD_PDOS``); unpack_from
None = SYNC."""


def _column_of(leg: str, field_name: str) -> int:
    if field_name in GLOBAL_COLUMNS or field_name in BRIDGE_COLUMNS:
        return SAMPLE_INDEX[field_name]
    if field_name.startswith("assistance_"):  # TPDO4 carries both legs' applied assistance
        return SAMPLE_INDEX[f"{field_name.removeprefix('assistance_')}_assistance"]
    if field_name.endswith("_target_torque"):
        return SAMPLE_INDEX[f"{leg}_{field_name}_nm"]
    return SAMPLE_INDEX[f"{leg}_{field_name}"]


def _routes(leg: str) -> dict[int, Route]:
    routes: dict[int, Route] = {SYNC_COB_ID: (None, 1, (), 0, False)}
    for bit, pdo in enumerate(BUS_PDOS):
        unpack = struct.Struct(pdo.struct_format).unpack_from
        cols = tuple(_column_of(leg, f.name) for f in pdo.fields)
        routes[pdo.cob_id] = (unpack, pdo.dlc, cols, 1 << bit, _is_slow(pdo))
    return routes


def _is_slow(pdo: PdoLayout) -> bool:
    return pdo in HELD_PDOS


def _scale_vector() -> npt.NDArray[np.float64]:
    scale = np.ones(N_SAMPLE_COLUMNS)
    for leg in LEGS:
        for pdo in BUS_PDOS:
            for f in pdo.fields:
                scale[_column_of(leg, f.name)] = f.scale or 1.0
    return scale


SLOW_COLUMNS: tuple[int, ...] = tuple(
    sorted({_column_of(leg, f.name) for leg in LEGS for p in HELD_PDOS for f in p.fields})
)


class Decoder:
    """SYNC/PDO decoder of both leg buses into a ring buffer of samples.

    Not thread-safe: one thread feeds it; ``Bridge`` serialises ``drain``/``latest`` with its lock.

    Args:
        bus_names: bus names in index order (``("right", "left")``); the index is the ``bus`` argument.
        tally: frame counters shared with the rest of the bridge.
        capacity_rows: ring buffer length in samples (power of two).
        skew_limit_cycles: how far one bus may lag before it counts as silent, in cycles.
    """

    def __init__(
        self,
        tally: FrameTally,
        bus_names: tuple[str, ...] = LEGS,
        capacity_rows: int = DEFAULT_CAPACITY_ROWS,
        skew_limit_cycles: int = DEFAULT_SKEW_LIMIT_CYCLES,
    ) -> None:
        if capacity_rows < 1 or capacity_rows & (capacity_rows - 1):
            raise ValueError(f"capacity_rows must be a power of two, got {capacity_rows}")
        if not 0 < skew_limit_cycles < _STAGING_ROWS // 2:
            raise ValueError(f"skew_limit_cycles must be within [1, {_STAGING_ROWS // 2 - 1}]")
        self.tally = tally
        self.bus_names = bus_names
        self.capacity_rows = capacity_rows
        self.skew_limit_cycles = skew_limit_cycles
        self._routes = [_routes(name) for name in bus_names]
        self._scale = _scale_vector()
        self._staging = np.full((_STAGING_ROWS, N_SAMPLE_COLUMNS), np.nan)
        self._staging_views = list(self._staging)
        self._staging_cycle = [-1] * _STAGING_ROWS
        self._presence = [0] * _STAGING_ROWS
        self._hold = np.full(N_SAMPLE_COLUMNS, np.nan)
        self._scratch = np.full(N_SAMPLE_COLUMNS, np.nan)
        self._slow = np.array(SLOW_COLUMNS, dtype=np.intp)
        self._ring = np.full((capacity_rows, N_SAMPLE_COLUMNS), np.nan)
        self._drain_out = np.empty((0, N_SAMPLE_COLUMNS))
        n = len(bus_names)
        self._bus_cycle = [-1] * n
        self._bus_counter = [0] * n
        self._bus_row: list[npt.NDArray[np.float64] | None] = [None] * n
        self._pdo_mask = [0] * n
        self.lost_syncs = [0] * n
        """SYNC cycles each bus skipped (counter gaps), per bus index."""
        self._first_cycle = -1
        self._next_commit = 0
        self._written = 0
        self._read = 0
        self.overrun_rows = 0
        """Samples overwritten in the ring before anyone drained them."""
        self._init_speed_state()

    def _init_speed_state(self) -> None:
        src = [SAMPLE_INDEX[f"{leg}_{name}"] for leg in LEGS for name in _SPEED_SOURCES]
        dst = [
            SAMPLE_INDEX[f"{leg}_{name.replace('angle_rad', 'velocity_rad_s')}"]
            for leg in LEGS
            for name in _SPEED_SOURCES
        ]
        self._pos_cols = np.array(src, dtype=np.intp)
        self._vel_cols = np.array(dst, dtype=np.intp)
        # Wire integers wrap at their width: int16 joint angles, int32 pulley positions.
        self._modulus = np.array([65536.0 if "pulley" not in SAMPLE_COLUMNS[c] else 2.0**32 for c in src])
        self._vel_scale = self._scale[self._pos_cols] * CYCLE_HZ
        self._prev_pos = np.full(len(src), np.nan)
        self._prev_cycle = np.zeros(len(src))
        self._stance_cols = (SAMPLE_INDEX["right_stance"], SAMPLE_INDEX["left_stance"])

    # -- receive path ------------------------------------------------------------------------------

    def feed(self, bus: int, cob_id: int, data: bytes | bytearray, now_s: float) -> bool:
        """Decode one frame if it is a SYNC or one of the layout's PDOs.

        Args:
            bus: bus index (0 right, 1 left).
            cob_id: the frame's 11-bit identifier.
            data: the payload.
            now_s: bridge clock, in s.

        Returns:
            False if the COB-ID is none of the decoder's (the caller classifies it); True otherwise,
            including malformed frames, which are counted and dropped.
        """
        route = self._routes[bus].get(cob_id)
        if route is None:
            return False
        unpack, dlc, cols, bit, slow = route
        if len(data) != dlc:
            self.tally.malformed(bus, FrameKind.WRONG_DLC, now_s)
        elif unpack is None:
            self._on_sync(bus, data[0], now_s)
        elif slow:
            self._on_slow_pdo(bus, unpack(data), cols, now_s)
        else:
            row = self._bus_row[bus]
            if row is None:
                self.tally.malformed(bus, FrameKind.PDO_WITHOUT_CYCLE, now_s)
            elif self._bus_cycle[bus] < self._next_commit:
                self.tally.malformed(bus, FrameKind.LATE_PDO, now_s)
            else:
                mask = self._pdo_mask[bus]
                if mask & bit:
                    self.tally.malformed(bus, FrameKind.REPEATED_PDO, now_s)
                else:
                    self.tally.count(bus, FrameKind.PDO)
                self._pdo_mask[bus] = mask | bit
                for c, v in zip(cols, unpack(data), strict=True):
                    row[c] = v
        return True

    def _on_slow_pdo(self, bus: int, values: tuple[int, ...], cols: tuple[int, ...], now_s: float) -> None:
        self.tally.count(bus, FrameKind.PDO)
        hold = self._hold
        for c, v in zip(cols, values, strict=True):
            hold[c] = v
        row = self._bus_row[bus]
        if row is not None and self._bus_cycle[bus] >= self._next_commit:
            for c, v in zip(cols, values, strict=True):
                row[c] = v

    def _on_sync(self, bus: int, counter: int, now_s: float) -> None:
        if not 1 <= counter <= SYNC_COUNTER_OVERFLOW:
            self.tally.malformed(bus, FrameKind.BAD_SYNC_COUNTER, now_s)
            return
        last = self._bus_cycle[bus]
        if last < 0 or self._lead_cycle() - last > self.skew_limit_cycles:
            cycle = self._aligned_cycle(bus, counter)
        else:
            delta = (counter - self._bus_counter[bus]) % SYNC_COUNTER_OVERFLOW
            if delta == 0:
                self.tally.malformed(bus, FrameKind.REPEATED_SYNC, now_s)
                return
            self.lost_syncs[bus] += delta - 1
            cycle = last + delta
        self.tally.count(bus, FrameKind.SYNC)
        self._bus_counter[bus] = counter
        self._bus_cycle[bus] = cycle
        if self._first_cycle < 0:
            self._first_cycle = self._next_commit = cycle
        self._commit()
        self._open(bus, cycle, counter, now_s)

    def _lead_cycle(self) -> int:
        return max(self._bus_cycle)

    def _aligned_cycle(self, bus: int, counter: int) -> int:
        """The cycle a (re)joining bus's SYNC counter belongs to: nearest the other buses' cycle."""
        others = [c for i, c in enumerate(self._bus_cycle) if i != bus and c >= 0]
        ref = max(others) if others else max(self._next_commit, counter - 1)
        # Cycles are numbered so that cycle % 240 == counter - 1; take the one nearest the reference.
        base = ref - ref % SYNC_COUNTER_OVERFLOW + counter - 1
        cycle = min(
            (base - SYNC_COUNTER_OVERFLOW, base, base + SYNC_COUNTER_OVERFLOW), key=lambda c: abs(c - ref)
        )
        return cycle

    def _open(self, bus: int, cycle: int, counter: int, now_s: float) -> None:
        self._pdo_mask[bus] = 0
        if cycle < self._next_commit:  # a lagging bus: its PDOs of this cycle come too late
            self._bus_row[bus] = self._scratch
            return
        slot = cycle % _STAGING_ROWS
        row = self._staging_views[slot]
        if self._staging_cycle[slot] != cycle:
            row.fill(np.nan)
            row[self._slow] = self._hold[self._slow]
            row[SAMPLE_INDEX["cycle"]] = cycle - self._first_cycle
            row[SAMPLE_INDEX["sync_counter"]] = counter
            row[SAMPLE_INDEX["receive_time_s"]] = now_s
            self._staging_cycle[slot] = cycle
            self._presence[slot] = 0
        self._presence[slot] |= 1 << bus
        self._bus_row[bus] = row

    def _commit(self) -> None:
        lead = self._lead_cycle()
        # A bus not heard yet counts as being just before the first cycle: it holds the samples back
        # for the skew limit, so a bus whose first SYNC is processed a little later still merges.
        cycles = [c if c >= 0 else self._first_cycle - 1 for c in self._bus_cycle]
        target = min(c for c in cycles if lead - c <= self.skew_limit_cycles) - 1
        while self._next_commit <= target:
            slot = self._next_commit % _STAGING_ROWS
            if self._staging_cycle[slot] == self._next_commit:
                self._emit(slot, self._next_commit)
            self._next_commit += 1

    def _emit(self, slot: int, cycle: int) -> None:
        """Scale one closed cycle into the ring, with speeds and stance."""
        raw = self._staging_views[slot]
        out = self._ring[self._written % self.capacity_rows]
        np.multiply(raw, self._scale, out=out)
        out[SAMPLE_INDEX["time_s"]] = (cycle - self._first_cycle) / CYCLE_HZ
        out[SAMPLE_INDEX["buses_present"]] = self._presence[slot]
        pos = raw[self._pos_cols]
        half = self._modulus / 2
        step = np.mod(pos - self._prev_pos + half, self._modulus) - half
        out[self._vel_cols] = step * self._vel_scale / (cycle - self._prev_cycle)
        seen = ~np.isnan(pos)
        self._prev_pos[seen] = pos[seen]
        self._prev_cycle[seen] = cycle
        state = raw[SAMPLE_INDEX["gait_state"]]
        if not math.isnan(state):
            bits = int(state)
            out[self._stance_cols[0]] = 1.0 if bits & STATE_STANCE_RIGHT else 0.0
            out[self._stance_cols[1]] = 1.0 if bits & STATE_STANCE_LEFT else 0.0
        self._written += 1
        if self._written - self._read > self.capacity_rows:
            self.overrun_rows += self._written - self._read - self.capacity_rows
            self._read = self._written - self.capacity_rows

    # -- consumers ---------------------------------------------------------------------------------

    @property
    def samples_written(self) -> int:
        """Samples committed since the start."""
        return self._written

    @property
    def pending_rows(self) -> int:
        """Committed samples not drained yet."""
        return self._written - self._read

    def latest(self) -> npt.NDArray[np.float64] | None:
        """A copy of the newest committed sample (``SAMPLE_COLUMNS``), or None before the first."""
        if self._written == 0:
            return None
        row: npt.NDArray[np.float64] = self._ring[(self._written - 1) % self.capacity_rows].copy()
        return row

    def drain(self, max_rows: int) -> tuple[npt.NDArray[np.float64], int]:
        """The oldest undrained samples, at most ``max_rows``, oldest first.

        Returns:
            ``(rows, count)``: ``rows`` is a ``(count, N_SAMPLE_COLUMNS)`` view of a buffer the decoder
            reuses: valid until the next ``drain``; copy it to keep it.
        """
        n = min(max_rows, self._written - self._read)
        if self._drain_out.shape[0] < n:
            self._drain_out = np.empty((max(n, 1024), N_SAMPLE_COLUMNS))
        start = self._read % self.capacity_rows
        first = min(n, self.capacity_rows - start)
        self._drain_out[:first] = self._ring[start : start + first]
        self._drain_out[first:n] = self._ring[: n - first]
        self._read += n
        return self._drain_out[:n], n

    def flush(self) -> None:
        """Commit every open cycle (end of a replay: no later SYNC will close them)."""
        lead = self._lead_cycle()
        if lead < 0:
            return
        while self._next_commit <= lead:
            slot = self._next_commit % _STAGING_ROWS
            if self._staging_cycle[slot] == self._next_commit:
                self._emit(slot, self._next_commit)
            self._next_commit += 1
        self._bus_row = [None] * len(self._bus_row)
