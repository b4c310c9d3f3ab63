"""A short real-time run: no SYNC lost, and the mean period is 1 ms (jitter is not asserted)."""

from __future__ import annotations

import itertools
import time

from conftest import Listen
from sim_helpers import drain

from cowalk import can_layout as lay
from orthosis_sim import RealtimeRunner, SimulatedDevice


def test_a_one_second_realtime_run_loses_no_sync_and_keeps_a_1_ms_mean_period(
    device: SimulatedDevice, listen: Listen
) -> None:
    handle = listen("right")
    runner = RealtimeRunner(device)
    runner.start()
    time.sleep(1.0)
    stats = runner.stop()
    assert runner.error is None and not runner.running
    counters = [m.data[0] for m in drain(handle) if m.arbitration_id == lay.SYNC_COB_ID]
    assert len(counters) == stats.cycles >= 900
    assert all((b - a) % lay.SYNC_COUNTER_OVERFLOW == 1 for a, b in itertools.pairwise(counters))
    assert abs(stats.mean_period_s - 1e-3) <= 1e-4
