"""Walking experiments on the simulated orthosis, and the paper's protocol (§IV)."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from cowalk.cable_differential import PulleyRatios
from cowalk.controller import CONTROL_PERIOD_S
from cowalk.device import COLUMNS, LEGS
from cowalk.gait_report import GaitReport, gait_report
from cowalk.simulator.orthosis import SimulatedOrthosis, SimulationConfig, TelemetryBlock, compile_kernels
from cowalk.simulator.settings import DeviceSettings
from cowalk.simulator.wearer import WearerProfile

FloatArray = npt.NDArray[np.float64]

WARMUP_STRIDES = 2
"""Strides walked before analysis starts: the start from rest on the reference is a transient."""
BLOCK_TICKS = 2000
"""Ticks simulated between progress reports and stride checks."""


@dataclass(frozen=True)
class ExperimentProtocol:
    """A walking experiment: a simulated session and how many strides to analyse.

    Attributes:
        name: short name.
        config: the simulated session.
        strides: complete strides to analyse per leg after the warm-up.
        warmup_strides: strides walked first and left out.
    """

    name: str
    config: SimulationConfig = field(default_factory=SimulationConfig)
    strides: int = 10
    warmup_strides: int = WARMUP_STRIDES


PAPER_2021 = ExperimentProtocol(
    name="paper-2021",
    config=SimulationConfig(
        wearer=WearerProfile(mass_kg=62.0, height_m=1.70, torque_share_right=0.0, torque_share_left=0.0),
        settings=DeviceSettings(
            assistance_right=1.0, assistance_left=1.0, gait_period_s=1.41, amplitude_scale=0.8
        ),
    ),
    strides=118,
)
"""Paper §IV: healthy male 170 cm / 62 kg walking passively, Winter × 4/5, period 1.41 s, 118 strides."""

PROTOCOLS = {PAPER_2021.name: PAPER_2021}


@dataclass(frozen=True)
class ExperimentRun:
    """The recorded run.

    Attributes:
        protocol: what was run.
        telemetry: every 1 kHz sample and the DSP's heel strikes.
        heel_strikes_s: per leg, the heel strikes that bound the analysed strides.
        wall_time_s: wall-clock time of the simulation.
    """

    protocol: ExperimentProtocol
    telemetry: TelemetryBlock
    heel_strikes_s: dict[str, FloatArray]
    wall_time_s: float

    @property
    def simulated_time_s(self) -> float:
        """Simulated seconds."""
        return float(self.telemetry.samples.shape[0]) * CONTROL_PERIOD_S

    @property
    def realtime_factor(self) -> float:
        """Simulated seconds per wall-clock second."""
        return self.simulated_time_s / self.wall_time_s if self.wall_time_s > 0 else float("inf")

    def columns(self) -> dict[str, FloatArray]:
        """Telemetry by column name."""
        return {name: self.telemetry.samples[:, i] for i, name in enumerate(COLUMNS)}

    def report(self) -> GaitReport:
        """The gait-cycle report over the analysed strides."""
        return gait_report(self.columns(), self.heel_strikes_s, PulleyRatios(*_ratios(self.protocol)))


def _ratios(protocol: ExperimentProtocol) -> tuple[float, float]:
    ratios = protocol.config.device.ratios
    return ratios.gamma_a, ratios.gamma_b


def _strikes_by_leg(strikes: FloatArray) -> dict[str, FloatArray]:
    return {name: strikes[strikes[:, 1] == leg, 0] for leg, name in enumerate(LEGS)}


def run_experiment(
    protocol: ExperimentProtocol, progress: Callable[[int, int], None] | None = None
) -> ExperimentRun:
    """Walk until both legs have completed the warm-up and the analysed strides.

    Args:
        protocol: the experiment.
        progress: called with (strides done, strides wanted) after each block.

    Returns:
        The run; heel strikes per leg keep the ``strides + 1`` strikes after the warm-up.
    """
    # Compile (or load) the kernels first, so that the wall time and the real-time factor measure walking.
    compile_kernels(protocol.config)
    orthosis = SimulatedOrthosis(protocol.config)
    blocks: list[TelemetryBlock] = []
    start = time.perf_counter()
    while True:
        blocks.append(orthosis.run(BLOCK_TICKS))
        strikes = np.vstack([b.heel_strikes for b in blocks])
        per_leg = _strikes_by_leg(strikes)
        done = min(s.size for s in per_leg.values()) - protocol.warmup_strides - 1
        if progress is not None:
            progress(max(0, min(done, protocol.strides)), protocol.strides)
        if done >= protocol.strides:
            break
    wall = time.perf_counter() - start
    samples = np.vstack([b.samples for b in blocks])
    telemetry = TelemetryBlock(samples=samples, heel_strikes=strikes)
    analysed = {
        leg: s[protocol.warmup_strides : protocol.warmup_strides + protocol.strides + 1]
        for leg, s in per_leg.items()
    }
    return ExperimentRun(protocol=protocol, telemetry=telemetry, heel_strikes_s=analysed, wall_time_s=wall)
