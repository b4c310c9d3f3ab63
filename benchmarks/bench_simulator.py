"""Simulated seconds per wall-clock second for one orthosis on one core (floor 20x, aim 100x)."""

from __future__ import annotations

import time

from benchmarks.common import report
from cowalk.simulator.orthosis import SimulatedOrthosis

FLOOR = 20.0
AIM = 100.0
SIMULATED_S = 60.0


def run() -> None:
    """Walk 60 simulated seconds after compiling, and print the real-time factor."""
    sim = SimulatedOrthosis()
    sim.run(100)  # compile or load numba's cache
    ticks = int(SIMULATED_S * 1000)
    start = time.perf_counter()
    sim.run(ticks)
    wall = time.perf_counter() - start
    factor = SIMULATED_S / wall
    report("simulator real-time factor (1 orthosis)", f"{factor:.0f}x", f">= {AIM:g}x", factor / AIM)
    report("  against the floor", f"{factor:.0f}x", f">= {FLOOR:g}x", factor / FLOOR)
    report("  per 1 kHz tick", f"{wall / ticks * 1e6:.1f} us", "<= 10 us", 10.0 / (wall / ticks * 1e6))
