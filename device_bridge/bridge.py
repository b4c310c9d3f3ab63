"""The ``Bridge``: owns the leg buses and ties decoder, heartbeats, EMCY, settings and recorder together.

Lock-step use (tests, replay): call ``poll()`` (frames pending on the buses) or ``feed()`` (one frame);
the injected clock is the time. Real time: ``start()`` runs the same ``poll()`` on a background thread;
``drain()``, ``latest()`` and ``status()`` may be called from any thread.
"""

from __future__ import annotations

import logging
import pathlib
import threading
import time
from collections.abc import Callable, Mapping

import can
import numpy as np
import numpy.typing as npt

from cowalk.can_layout import (
    BRIDGE_NODE_ID,
    HEARTBEAT_BASE,
    SDO_RX_BASE,
    SDO_TX_BASE,
    BusLoad,
    computed_bus_loads,
)
from device_bridge.alarms import Alarm, AlarmBook
from device_bridge.bus_factory import LEGS, open_bus, open_buses
from device_bridge.decoder import DEFAULT_CAPACITY_ROWS, SAMPLE_COLUMNS, Decoder
from device_bridge.emcy import EmcyConsumer
from device_bridge.errors import BridgeError
from device_bridge.heartbeat import HeartbeatConsumer, HeartbeatProducer
from device_bridge.lateness import LatenessMonitor
from device_bridge.recorder import Recorder
from device_bridge.settings import SettingsClient
from device_bridge.status import BridgeStatus, BusLoadMeter, BusStatus, NodeStatus
from device_bridge.traffic import MALFORMED_KINDS, FrameKind, FrameTally

logger = logging.getLogger(__name__)

POLL_BATCH_FRAMES = 32
"""Frames taken from one bus before turning to the other, so the two buses' cycles stay aligned."""
POLL_INTERVAL_S = 0.002
"""Pause of the background thread between two polls, in s: 2 ms of traffic is ~13 frames a bus."""
TICK_INTERVAL_S = 0.01
"""``feed`` runs the heartbeat producer and consumer at most this often, in s."""
NMT_COB_ID = 0x000


class Bridge:
    """The device bridge.

    Args:
        buses: ``{"right": bus, "left": bus}`` the bridge polls (None for replay: ``feed`` only).
        clock: time source in s (monotonic); tests pass simulated time.
        open_settings_bus: opens a separate handle on the right bus for each SDO settings session (None: no
            settings client).
        recorder: records raw traffic from its own handles (the bridge polls and closes it).
        produce_heartbeat: send the bridge's heartbeat on ``buses``.
        capacity_rows: decoder ring length in samples.
        owns_buses: shut ``buses`` down on ``close``.
    """

    def __init__(
        self,
        buses: Mapping[str, can.BusABC] | None,
        *,
        clock: Callable[[], float] = time.monotonic,
        open_settings_bus: Callable[[], can.BusABC] | None = None,
        recorder: Recorder | None = None,
        produce_heartbeat: bool = True,
        capacity_rows: int = DEFAULT_CAPACITY_ROWS,
        owns_buses: bool = False,
    ) -> None:
        self.clock = clock
        self.buses = dict(buses or {})
        if self.buses and set(self.buses) != set(LEGS):
            raise BridgeError(f"expected buses named {', '.join(LEGS)}, got {', '.join(sorted(self.buses))}")
        self._bus_list = [(LEGS.index(name), bus) for name, bus in self.buses.items()]
        self.tally = FrameTally(LEGS)
        self.alarms = AlarmBook()
        self.decoder = Decoder(self.tally, LEGS, capacity_rows)
        self.heartbeats = HeartbeatConsumer(self.alarms, LEGS)
        self.lateness = LatenessMonitor(self.alarms, len(LEGS))
        self.emcy = EmcyConsumer(self.alarms, LEGS)
        self.producer = HeartbeatProducer(self.buses) if produce_heartbeat and self.buses else None
        self.recorder = recorder
        self._settings = SettingsClient(open_settings_bus) if open_settings_bus is not None else None
        self._owns_buses = owns_buses
        self._meters = [BusLoadMeter() for _ in LEGS]
        self._computed: tuple[BusLoad, ...] = computed_bus_loads()
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._last_tick_s = float("-inf")
        self.recv_errors = 0
        self._unhandled_logged_s = float("-inf")

    @classmethod
    def open(
        cls,
        spec: str,
        *,
        record: str | pathlib.Path | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> Bridge:
        """Open the buses of a ``--can`` specification, a settings-handle opener and, if asked, a recorder.

        Raises:
            BusSpecError: a bad specification or a bus that does not open.
            RecordingError: a record path of an unsupported format.
        """
        buses = open_buses(spec)
        extra: list[can.BusABC] = []
        try:
            recorder = None
            if record is not None:
                record_buses = open_buses(spec)
                extra += record_buses.values()
                recorder = Recorder(record_buses, record)
        except BridgeError:
            for bus in [*buses.values(), *extra]:
                bus.shutdown()
            raise
        return cls(
            buses,
            clock=clock,
            open_settings_bus=lambda: open_bus(spec, "right"),
            recorder=recorder,
            owns_buses=True,
        )

    # -- receive path ------------------------------------------------------------------------------

    def poll(self, max_frames: int = 1 << 20) -> int:
        """Process the frames pending on both buses (round robin), then run the periodic duties.

        Returns:
            Frames processed.
        """
        done = 0
        with self._lock:
            now = self.clock()
            while done < max_frames:
                got = 0
                for index, bus in self._bus_list:
                    got += self._drain_bus(index, bus, now)
                done += got
                if got == 0:
                    break
                now = self.clock()
            self._tick(now)
        return done

    def _drain_bus(self, index: int, bus: can.BusABC, now_s: float) -> int:
        got = 0
        while got < POLL_BATCH_FRAMES:
            try:
                msg = bus.recv(timeout=0.0)
            except (can.CanError, OSError) as exc:  # a dead link peer surfaces as OSError
                self.recv_errors += 1
                if self.recv_errors == 1 or self.recv_errors % 1000 == 0:
                    logger.warning(
                        "receive failed on the %s bus (%s failures): %s", LEGS[index], self.recv_errors, exc
                    )
                break
            if msg is None:
                self.lateness.caught_up(index, now_s)
                break
            self.lateness.on_frame(index, msg.timestamp)
            self._dispatch(index, msg, now_s)
            got += 1
        return got

    def feed(self, bus: str, msg: can.Message, now_s: float) -> None:
        """Process one frame of bus ``bus`` (``right``/``left``) at bridge time ``now_s`` (replay).

        Fed frames have no receive queue, so the bridge's lateness is measured by ``poll`` only.
        """
        with self._lock:
            self._dispatch(LEGS.index(bus), msg, now_s)
            if now_s - self._last_tick_s >= TICK_INTERVAL_S:
                self._tick(now_s)

    def _dispatch(self, bus: int, msg: can.Message, now_s: float) -> None:
        """Classify and handle one frame; never raises."""
        try:
            self._meters[bus].add(now_s, len(msg.data))
            # The frame's own time (the interface's stamp; unstamped: now) judges heartbeat timeouts.
            frame_s = msg.timestamp if msg.timestamp > 0.0 else now_s
            self.heartbeats.on_frame(bus, frame_s, now_s)
            kind = self._classify(bus, msg, now_s, frame_s)
        except Exception:
            kind = FrameKind.UNHANDLED
            if now_s - self._unhandled_logged_s >= 1.0:
                self._unhandled_logged_s = now_s
                logger.exception("a frame on the %s bus could not be handled: %s", LEGS[bus], msg)
        if kind is None:
            return
        if kind >= FrameKind.ERROR_FRAME:
            self.tally.malformed(bus, kind, now_s)
        else:
            self.tally.count(bus, kind)

    def _classify(  # noqa: PLR0911
        self, bus: int, msg: can.Message, now_s: float, frame_s: float
    ) -> FrameKind | None:
        """Handle one frame stamped ``frame_s``; returns its kind, or None if the decoder counted it."""
        if msg.is_error_frame:
            return FrameKind.ERROR_FRAME
        if msg.is_remote_frame:
            return FrameKind.REMOTE_FRAME
        if msg.is_extended_id:
            return FrameKind.EXTENDED_ID
        if msg.is_fd:
            return FrameKind.FD_FRAME
        cob, data = msg.arbitration_id, msg.data
        if self.decoder.feed(bus, cob, data, now_s):
            return None
        if HEARTBEAT_BASE < cob <= HEARTBEAT_BASE + 0x7F:
            return self._on_heartbeat(bus, cob - HEARTBEAT_BASE, data, now_s, frame_s)
        if self.emcy.is_emcy(cob):
            return FrameKind.EMCY if self.emcy.on_emcy(bus, cob, data, now_s) else FrameKind.WRONG_DLC
        if SDO_TX_BASE < cob <= SDO_TX_BASE + 0x7F or SDO_RX_BASE < cob <= SDO_RX_BASE + 0x7F:
            return FrameKind.SDO if len(data) == 8 else FrameKind.WRONG_DLC
        if cob == NMT_COB_ID:
            return FrameKind.NMT if len(data) == 2 else FrameKind.WRONG_DLC
        return FrameKind.UNKNOWN_COB_ID

    def _on_heartbeat(
        self, bus: int, node: int, data: bytes | bytearray, now_s: float, frame_s: float
    ) -> FrameKind:
        if len(data) != 1:
            return FrameKind.WRONG_DLC
        if node == BRIDGE_NODE_ID:
            return FrameKind.OWN_HEARTBEAT
        if not self.heartbeats.is_consumed(node):
            return FrameKind.UNKNOWN_COB_ID
        if self.heartbeats.on_heartbeat(bus, node, data[0], now_s, frame_s):
            return FrameKind.HEARTBEAT
        return FrameKind.BAD_HEARTBEAT_STATE

    def tick(self, now_s: float | None = None) -> None:
        """Run the periodic duties now: own heartbeat, heartbeat timeouts, own lateness, recorder."""
        with self._lock:
            self._tick(self.clock() if now_s is None else now_s)

    def _tick(self, now_s: float) -> None:
        self._last_tick_s = now_s
        if self.producer is not None:
            self.producer.tick(now_s)
        self.heartbeats.check(now_s)
        self.lateness.check(now_s)
        if self.recorder is not None:
            self.recorder.poll()

    # -- background mode ---------------------------------------------------------------------------

    def start(self) -> None:
        """Poll on a background thread until ``stop()``."""
        if self._thread is not None:
            raise BridgeError("the bridge is already running")
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="device-bridge", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        # Drain on a timer rather than wake on each frame: a thread woken ~12,700 times a second contends
        # for the GIL with everything else in the process (the in-process simulated device above all).
        while not self._stop.is_set():
            self.poll()
            self._stop.wait(POLL_INTERVAL_S)

    def stop(self) -> None:
        """Stop the background thread (no-op if not running)."""
        if self._thread is None:
            return
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._thread = None

    def close(self) -> None:
        """Stop, finish the recording, stop the settings client, and shut down owned buses."""
        self.stop()
        with self._lock:
            self.decoder.flush()
        if self.recorder is not None:
            self.recorder.close()
            for bus in self.recorder.buses.values():
                bus.shutdown()
        if self._settings is not None:
            self._settings.close()
        if self._owns_buses:
            for bus in self.buses.values():
                bus.shutdown()

    def __enter__(self) -> Bridge:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- consumers ---------------------------------------------------------------------------------

    @property
    def settings(self) -> SettingsClient:
        """The SDO settings client of the controller node."""
        if self._settings is None:
            raise BridgeError("this bridge has no settings client: it was built without a way to open one")
        return self._settings

    def drain(self, max_rows: int) -> tuple[npt.NDArray[np.float64], int]:
        """A copy of the oldest undrained samples (``SAMPLE_COLUMNS``), at most ``max_rows``.

        Returns:
            ``(rows, n)``: a ``(n, N_SAMPLE_COLUMNS)`` array the caller owns.
        """
        with self._lock:
            rows, n = self.decoder.drain(max_rows)
            return rows.copy(), n

    def latest(self) -> npt.NDArray[np.float64] | None:
        """A copy of the newest sample, or None before the first."""
        with self._lock:
            return self.decoder.latest()

    def active_alarms(self) -> tuple[Alarm, ...]:
        """Active alarms, oldest first."""
        with self._lock:
            return self.alarms.active()

    def status(self, now_s: float | None = None) -> BridgeStatus:
        """A snapshot of measured rates and load next to the budget, nodes, alarms and counters."""
        with self._lock:
            now = self.clock() if now_s is None else now_s
            buses = []
            for index, name in enumerate(LEGS):
                frames_s, bits_s = self._meters[index].rates(now)
                budget = self._computed[index]
                buses.append(
                    BusStatus(
                        name,
                        frames_s,
                        bits_s,
                        bits_s / budget.bitrate_bit_s,
                        budget.frames_per_s,
                        budget.load_fraction,
                        self.tally.total(index),
                        sum(self.tally.get(index, k) for k in MALFORMED_KINDS),
                        self.decoder.lost_syncs[index],
                    )
                )
            nodes = tuple(
                NodeStatus(bus, node, rec.state, rec.since_s)
                for bus, recs in self.heartbeats.records().items()
                for node, rec in recs.items()
            )
            latest = self.decoder.latest()
            return BridgeStatus(
                time_s=now,
                buses=tuple(buses),
                nodes=nodes,
                alarms=self.alarms.active(),
                malformed=self.tally.malformed_counts(),
                lost_syncs=sum(self.decoder.lost_syncs),
                samples_written=self.decoder.samples_written,
                overrun_rows=self.decoder.overrun_rows,
                latest=None if latest is None else dict(zip(SAMPLE_COLUMNS, latest.tolist(), strict=True)),
            )
