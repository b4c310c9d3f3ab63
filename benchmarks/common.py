"""Timing helpers shared by the benchmarks."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass


@dataclass(frozen=True)
class Timing:
    """Wall-clock seconds of repeated runs."""

    runs_s: list[float]

    @property
    def best_s(self) -> float:
        return min(self.runs_s)

    @property
    def median_s(self) -> float:
        return statistics.median(self.runs_s)


def time_runs(work: Callable[[], object], repeats: int = 5, warmup: int = 1) -> Timing:
    """Run ``work`` ``warmup`` times untimed, then ``repeats`` times timed."""
    for _ in range(warmup):
        work()
    runs = []
    for _ in range(repeats):
        start = time.perf_counter()
        work()
        runs.append(time.perf_counter() - start)
    return Timing(runs)


def report(name: str, figure: str, aim: str, ratio: float) -> None:
    """One line of the benchmark table; ratio > 1 means better than the aim."""
    verdict = "meets aim" if ratio >= 1.0 else "misses aim"
    print(f"{name:<44} {figure:>18}   aim {aim:<14} x{ratio:6.2f}  {verdict}")
