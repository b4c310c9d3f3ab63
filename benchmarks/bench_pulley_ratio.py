"""Time of the pulley-ratio optimiser at the defaults (issue: aim < 2 s on one core)."""

from __future__ import annotations

from benchmarks.common import report, time_runs
from cowalk.pulley_ratio import optimize

AIM_S = 2.0


def run() -> None:
    """Time ``optimize()`` and print it against the aim."""
    timing = time_runs(optimize, repeats=5)
    report(
        "design optimize (defaults, 1 core)",
        f"{timing.median_s * 1e3:.0f} ms median",
        f"< {AIM_S:g} s",
        AIM_S / timing.median_s,
    )
