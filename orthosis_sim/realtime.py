"""``RealtimeRunner``: the simulated device at 1 kHz of wall-clock time, in a thread.

The schedule is absolute (cycle ``k`` is due at ``t0 + k·period``, ``time.perf_counter``), so sleeping
never drifts: a late cycle is caught up in a burst with the ones after it, and simulated time stays equal
to wall time on average. A cycle that starts more than one period late counts as an overrun; when the
runner falls more than ``MAX_LAG_S`` behind (a stalled machine) it re-anchors the schedule instead of
bursting for ever, and counts that too.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass

from cowalk.can_layout import CYCLE_HZ
from cowalk.simulator.orthosis import compile_kernels
from orthosis_sim.device import SimulatedDevice

logger = logging.getLogger(__name__)

CYCLE_PERIOD_S = 1.0 / CYCLE_HZ
MAX_BURST_CYCLES = 50
"""Cycles run back to back before the runner looks at the clock and the stop flag again."""
MAX_LAG_S = 0.1
"""Further behind than this, the schedule is re-anchored (simulated time then lags wall time)."""
JOIN_TIMEOUT_S = 2.0


@dataclass
class RunnerStats:
    """What a run did.

    Attributes:
        cycles: control cycles run.
        overruns: cycles started more than one period late.
        reanchors: times the schedule was re-anchored after a stall.
        elapsed_s: wall time from the start of the first cycle to the start of the last, in s.
    """

    cycles: int = 0
    overruns: int = 0
    reanchors: int = 0
    elapsed_s: float = 0.0

    @property
    def mean_period_s(self) -> float:
        """Mean wall time per cycle in s (0 before two cycles)."""
        return self.elapsed_s / (self.cycles - 1) if self.cycles > 1 else 0.0


class RealtimeRunner:
    """Runs ``device.cycle()`` every ``period_s`` in a daemon thread until ``stop()``."""

    def __init__(self, device: SimulatedDevice, period_s: float = CYCLE_PERIOD_S) -> None:
        """Args:
        device: the device (nothing else may call its ``cycle()`` while the runner runs).
        period_s: the control period in s.
        """
        self.device = device
        self.period_s = period_s
        self.stats = RunnerStats()
        self.error: BaseException | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def running(self) -> bool:
        """True while the thread runs."""
        return self._thread is not None and self._thread.is_alive()

    def start(self) -> None:
        """Compile the simulator's kernels (blocking: the first time on a fresh checkout takes a while), then
        start the thread (once), so the device's first real-time cycle is not a compile."""
        if self._thread is not None:
            raise RuntimeError("the runner was already started")
        compile_kernels(self.device.orthosis.config)
        self._thread = threading.Thread(target=self._run, name="orthosis-sim-1khz", daemon=True)
        self._thread.start()

    def stop(self) -> RunnerStats:
        """Stop after the current burst, wait for the thread, and log a summary."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(JOIN_TIMEOUT_S)
        s = self.stats
        logger.info(
            "real-time run: %s cycles, mean period %.4f ms, %s overruns, %s re-anchors",
            s.cycles,
            1e3 * s.mean_period_s,
            s.overruns,
            s.reanchors,
        )
        return s

    def __enter__(self) -> RealtimeRunner:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _run(self) -> None:
        try:
            self._loop()
        except BaseException as exc:
            self.error = exc
            logger.exception("the real-time runner stopped on an error")

    def _loop(self) -> None:
        period = self.period_s
        stats = self.stats
        clock = time.perf_counter
        t_start = clock()
        anchor, k = t_start, 0  # cycle k of the current anchor is due at anchor + k·period
        cycle = self.device.cycle
        while not self._stop.is_set():
            now = clock()
            due = anchor + k * period
            if now < due:
                time.sleep(due - now)
                continue
            if now - due > MAX_LAG_S:
                stats.reanchors += 1
                anchor, k = now, 0
            for _ in range(MAX_BURST_CYCLES):
                started = clock()
                if started - (anchor + k * period) > period:
                    stats.overruns += 1
                cycle()
                stats.cycles += 1
                stats.elapsed_s = started - t_start
                k += 1
                if clock() < anchor + k * period:
                    break
