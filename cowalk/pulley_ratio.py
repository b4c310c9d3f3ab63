"""Pulley-ratio optimisation of the cable differential (paper §II.C, Eq. 6-8).

``J(γa, γb) = max_t‖ν_a‖∞ + max_t‖ν_b‖∞`` with ``ν = [q̇/q̇_lim, τ/τ_lim]`` per driving pulley. J is
non-smooth, and at the defaults its minimum is a flat region rather than a point: the hip moment at heel
contact pins ``|τ_a| + |τ_b| ≥ |τ_h|``, so ``J ≥ max|τ_h| / τ_lim`` and many ratios reach that floor.
So the optimiser scans a grid, refines it around the minimum, polishes with Nelder-Mead, reports the
whole optimal region (J within ``REGION_TOLERANCE`` of J*), and picks one point by a stated tie-break:

1. share the load: minimise the worse pulley's ``max_t‖ν‖∞`` (both actuators are identical);
2. then keep the speed margin: minimise the larger normalised pulley speed.

Peaks factor: ``max_t|τ_a| = max_t|γb·τ_h − τ_k| / (γa+γb)`` depends on γa only through the divisor,
and ``max_t|q̇_a|`` only on γa, so a whole grid costs O(grid + samples · axis) instead of O(grid · samples).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.optimize import minimize

from cowalk.actuator import ActuatorLimits
from cowalk.cable_differential import PulleyRatios, pulley_from_joint, pulley_torque_from_joint_torque
from cowalk.design_spec import DesignLoad, design_load
from cowalk.errors import ParameterError

FloatArray = npt.NDArray[np.float64]

REGION_TOLERANCE = 1e-3
"""A ratio pair belongs to the optimal region when its J is within this of J*."""
TIE_TOLERANCE = 1e-3
TIE_BREAK_TEXT = (
    "among ratio pairs with J within 1e-3 of J*: first the smallest worse-pulley load "
    "max(|nu_a|inf, |nu_b|inf) (within 1e-3), then the smallest peak normalised pulley speed"
)
"""The tie-break in words, for reports of a result (CLI, API)."""
PAPER_RATIOS = PulleyRatios(1.88, 0.67)
"""The paper's optimum (§II.C); the device was built with 1.86 / 0.64 (``cable_differential``)."""
"""Tie-break step 1 keeps the region points whose worse-pulley load is within this of the lowest."""
COARSE_STEP = 0.01
"""Grid step of the first scan, over ``GAMMA_RANGE``."""
FINE_STEP = 0.001
"""Grid step of the refined scan; the region bounds are accurate to it."""
GAMMA_RANGE = (0.01, 4.0)
"""Scanned range of each ratio. The paper's Fig. 5 plots a similar window."""
REFINE_BAND = 0.02
"""The refined scan covers the cells with J within this of the coarse minimum."""


@dataclass(frozen=True)
class PulleyLoad:
    """Peak load of one driving pulley over the stride.

    Attributes:
        peak_torque_nm: max_t |τ| in N·m.
        peak_speed_rad_s: max_t |q̇| in rad/s.
        nu_max: max_t ‖ν‖∞, the larger of the two normalised peaks.
    """

    peak_torque_nm: float
    peak_speed_rad_s: float
    nu_max: float


@dataclass(frozen=True)
class RatioEvaluation:
    """The actuator loads one pair of ratios gives.

    Attributes:
        ratios: the evaluated pair.
        limits: the actuator limits used to normalise.
        pulley_a, pulley_b: peak loads.
        j: the cost of Eq. 8.
    """

    ratios: PulleyRatios
    limits: ActuatorLimits
    pulley_a: PulleyLoad
    pulley_b: PulleyLoad

    @property
    def j(self) -> float:
        """J = ‖ν_a‖∞^max + ‖ν_b‖∞^max (Eq. 8)."""
        return self.pulley_a.nu_max + self.pulley_b.nu_max


@dataclass(frozen=True)
class CostLandscape:
    """J over a rectangular grid of ratios (paper Fig. 5).

    Attributes:
        gamma_a: grid values of γa, shape (Na,).
        gamma_b: grid values of γb, shape (Nb,).
        j: J at each pair, shape (Na, Nb).
        worse_pulley: max(‖ν_a‖∞^max, ‖ν_b‖∞^max), shape (Na, Nb).
        peak_speed: max of the two normalised pulley speed peaks, shape (Na, Nb).
    """

    gamma_a: FloatArray
    gamma_b: FloatArray
    j: FloatArray
    worse_pulley: FloatArray
    peak_speed: FloatArray


@dataclass(frozen=True)
class OptimalRegion:
    """Bounding box of the ratio pairs with J ≤ J* + tolerance, on the refined grid.

    Attributes:
        gamma_a: (low, high) of γa.
        gamma_b: (low, high) of γb.
        tolerance: the J tolerance defining the region.
        grid_step: resolution of the bounds.
        n_points: refined grid points inside the region.
    """

    gamma_a: tuple[float, float]
    gamma_b: tuple[float, float]
    tolerance: float
    grid_step: float
    n_points: int

    def contains(self, ratios: PulleyRatios) -> bool:
        """Whether a pair lies inside the bounding box."""
        return bool(
            self.gamma_a[0] <= ratios.gamma_a <= self.gamma_a[1]
            and self.gamma_b[0] <= ratios.gamma_b <= self.gamma_b[1]
        )


@dataclass(frozen=True)
class OptimizationResult:
    """What the optimiser found.

    Attributes:
        j_min: J*, the lowest cost found (grid, then polished).
        j_floor: ``max|τ_h| / τ_lim``, a lower bound no ratios can beat.
        argmin: the pair where J* was found.
        optimal_region: the flat region around J*.
        chosen: the pair the tie-break picks, evaluated.
        landscape: the coarse scan, for plotting.
    """

    j_min: float
    j_floor: float
    argmin: PulleyRatios
    optimal_region: OptimalRegion
    chosen: RatioEvaluation
    landscape: CostLandscape


@dataclass(frozen=True)
class _AxisPeaks:
    """Per-axis factors of the pulley peaks over the stride."""

    speed_a: FloatArray  # max_t |q̇_h − γa q̇_k| for each γa
    speed_b: FloatArray  # max_t |q̇_h + γb q̇_k| for each γb
    torque_a_numerator: FloatArray  # max_t |γb τ_h − τ_k| for each γb
    torque_b_numerator: FloatArray  # max_t |γa τ_h + τ_k| for each γa


def _axis_peaks(gamma_a: FloatArray, gamma_b: FloatArray, load: DesignLoad) -> _AxisPeaks:
    def peak(gamma: FloatArray, base: FloatArray, slope: FloatArray, sign: float) -> FloatArray:
        peaks: FloatArray = np.max(np.abs(base[None, :] + sign * gamma[:, None] * slope[None, :]), axis=1)
        return peaks

    return _AxisPeaks(
        speed_a=peak(gamma_a, load.hip_speed_rad_s, load.knee_speed_rad_s, -1.0),
        speed_b=peak(gamma_b, load.hip_speed_rad_s, load.knee_speed_rad_s, 1.0),
        torque_a_numerator=peak(gamma_b, -load.knee_torque_nm, load.hip_torque_nm, 1.0),
        torque_b_numerator=peak(gamma_a, load.knee_torque_nm, load.hip_torque_nm, 1.0),
    )


def cost_landscape(
    gamma_a: FloatArray,
    gamma_b: FloatArray,
    load: DesignLoad | None = None,
    limits: ActuatorLimits | None = None,
) -> CostLandscape:
    """J and the tie-break measures over a grid of ratios.

    Args:
        gamma_a: values of γa (> 0), shape (Na,).
        gamma_b: values of γb (> 0), shape (Nb,).
        load: joint trajectories to cover; the design load by default.
        limits: actuator limits; the defaults by default.

    Returns:
        The landscape on the (Na, Nb) grid.

    Raises:
        ParameterError: a ratio is not > 0.
    """
    load = load or design_load()
    limits = limits or ActuatorLimits()
    gamma_a = np.asarray(gamma_a, dtype=np.float64)
    gamma_b = np.asarray(gamma_b, dtype=np.float64)
    if np.any(gamma_a <= 0.0) or np.any(gamma_b <= 0.0):
        raise ParameterError("pulley ratios must be > 0")
    peaks = _axis_peaks(gamma_a, gamma_b, load)
    total = gamma_a[:, None] + gamma_b[None, :]
    speed_a = (peaks.speed_a / limits.speed_limit_rad_s)[:, None]
    speed_b = (peaks.speed_b / limits.speed_limit_rad_s)[None, :]
    torque_a = peaks.torque_a_numerator[None, :] / total / limits.torque_limit_nm
    torque_b = peaks.torque_b_numerator[:, None] / total / limits.torque_limit_nm
    nu_a = np.maximum(speed_a, torque_a)
    nu_b = np.maximum(speed_b, torque_b)
    return CostLandscape(
        gamma_a=gamma_a,
        gamma_b=gamma_b,
        j=nu_a + nu_b,
        worse_pulley=np.maximum(nu_a, nu_b),
        peak_speed=np.maximum(speed_a, speed_b),
    )


def normalised_trajectories(
    ratios: PulleyRatios, load: DesignLoad | None = None, limits: ActuatorLimits | None = None
) -> tuple[FloatArray, FloatArray]:
    """ν_a(t) and ν_b(t) of Eq. 6 over the stride (paper Fig. 4).

    Args:
        ratios: the pulley ratios.
        load: joint trajectories; the design load by default.
        limits: actuator limits; the defaults by default.

    Returns:
        ``(nu_a, nu_b)``, each of shape (samples, 2): normalised speed, normalised torque.
    """
    load = load or design_load()
    limits = limits or ActuatorLimits()
    speed_a, speed_b = pulley_from_joint(load.hip_speed_rad_s, load.knee_speed_rad_s, ratios)
    torque_a, torque_b = pulley_torque_from_joint_torque(load.hip_torque_nm, load.knee_torque_nm, ratios)
    return (
        np.column_stack([speed_a / limits.speed_limit_rad_s, torque_a / limits.torque_limit_nm]),
        np.column_stack([speed_b / limits.speed_limit_rad_s, torque_b / limits.torque_limit_nm]),
    )


def evaluate(
    ratios: PulleyRatios, load: DesignLoad | None = None, limits: ActuatorLimits | None = None
) -> RatioEvaluation:
    """Peak pulley loads and J for one pair of ratios.

    Args:
        ratios: the pulley ratios.
        load: joint trajectories; the design load by default.
        limits: actuator limits; the defaults by default.

    Returns:
        The evaluation.
    """
    limits = limits or ActuatorLimits()
    nu_a, nu_b = normalised_trajectories(ratios, load, limits)

    def pulley(nu: FloatArray) -> PulleyLoad:
        peak = np.max(np.abs(nu), axis=0)
        return PulleyLoad(
            peak_torque_nm=float(peak[1] * limits.torque_limit_nm),
            peak_speed_rad_s=float(peak[0] * limits.speed_limit_rad_s),
            nu_max=float(peak.max()),
        )

    return RatioEvaluation(ratios=ratios, limits=limits, pulley_a=pulley(nu_a), pulley_b=pulley(nu_b))


def _grid(low: float, high: float, step: float) -> FloatArray:
    low = max(low, step)
    return np.arange(np.floor(low / step), np.ceil(high / step) + 1) * step


def _polish(start: PulleyRatios, load: DesignLoad, limits: ActuatorLimits) -> tuple[float, PulleyRatios]:
    def cost(x: FloatArray) -> float:
        if x[0] <= 0.0 or x[1] <= 0.0:
            return float("inf")
        return evaluate(PulleyRatios(float(x[0]), float(x[1])), load, limits).j

    found = minimize(
        cost,
        np.array([start.gamma_a, start.gamma_b]),
        method="Nelder-Mead",
        options={"xatol": 1e-7, "fatol": 1e-10, "initial_simplex": None},
    )
    return float(found.fun), PulleyRatios(float(found.x[0]), float(found.x[1]))


def optimize(
    load: DesignLoad | None = None,
    limits: ActuatorLimits | None = None,
    progress: Callable[[str], None] | None = None,
) -> OptimizationResult:
    """Minimise J over γa, γb > 0 and describe the optimal region (Eq. 7).

    Args:
        load: joint trajectories; the design load by default.
        limits: actuator limits; the defaults by default.
        progress: called with a short text as each stage starts.

    Returns:
        J*, its region, the tie-broken choice and the coarse landscape.
    """
    load = load or design_load()
    limits = limits or ActuatorLimits()
    say = progress or (lambda _text: None)

    say("scanning the coarse grid")
    axis = _grid(*GAMMA_RANGE, COARSE_STEP)
    coarse = cost_landscape(axis, axis, load, limits)
    near = np.argwhere(coarse.j <= coarse.j.min() + REFINE_BAND)
    lo_a, hi_a = axis[near[:, 0].min()] - COARSE_STEP, axis[near[:, 0].max()] + COARSE_STEP
    lo_b, hi_b = axis[near[:, 1].min()] - COARSE_STEP, axis[near[:, 1].max()] + COARSE_STEP

    say("refining around the minimum")
    fine = cost_landscape(_grid(lo_a, hi_a, FINE_STEP), _grid(lo_b, hi_b, FINE_STEP), load, limits)
    best = np.unravel_index(np.argmin(fine.j), fine.j.shape)
    grid_best = PulleyRatios(float(fine.gamma_a[best[0]]), float(fine.gamma_b[best[1]]))

    say("polishing with Nelder-Mead")
    j_polished, polished = _polish(grid_best, load, limits)
    j_min = min(float(fine.j[best]), j_polished)
    argmin = polished if j_polished < fine.j[best] else grid_best

    # The region is what the fine grid resolves: where the valley is narrower than a grid step, the polished
    # J* lies more than the tolerance below every grid point, and the region is then the best grid points.
    region_mask = fine.j <= max(j_min, float(fine.j[best])) + REGION_TOLERANCE
    rows, cols = np.nonzero(region_mask)
    region = OptimalRegion(
        gamma_a=(float(fine.gamma_a[rows.min()]), float(fine.gamma_a[rows.max()])),
        gamma_b=(float(fine.gamma_b[cols.min()]), float(fine.gamma_b[cols.max()])),
        tolerance=REGION_TOLERANCE,
        grid_step=FINE_STEP,
        n_points=int(rows.size),
    )
    chosen = _tie_break(fine, region_mask)
    return OptimizationResult(
        j_min=j_min,
        j_floor=float(np.max(np.abs(load.hip_torque_nm)) / limits.torque_limit_nm),
        argmin=argmin,
        optimal_region=region,
        chosen=evaluate(chosen, load, limits),
        landscape=coarse,
    )


def _tie_break(landscape: CostLandscape, region_mask: npt.NDArray[np.bool_]) -> PulleyRatios:
    """Pick one pair of the region: balance the pulleys, then keep the speed margin (module docstring)."""
    worse = np.where(region_mask, landscape.worse_pulley, np.inf)
    balanced = worse <= worse.min() + TIE_TOLERANCE
    speed = np.where(balanced, landscape.peak_speed, np.inf)
    row, col = np.unravel_index(np.argmin(speed), speed.shape)
    return PulleyRatios(float(landscape.gamma_a[row]), float(landscape.gamma_b[col]))
