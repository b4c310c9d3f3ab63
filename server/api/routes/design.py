"""``GET /design/pulley-ratio``: the pulley-ratio optimiser of paper §II.C for the dashboard's Design page.

The optimiser (``cowalk.pulley_ratio.optimize``) scans, refines and polishes; where J* lies on a wide flat
region its refined grid is large, so one optimisation runs at a time (bounded memory) and recent answers
are cached (the page recomputes as the user types).
"""

from __future__ import annotations

import threading
from functools import lru_cache
from typing import Annotated

import numpy as np
import numpy.typing as npt
from fastapi import APIRouter, Query

from cowalk.actuator import PULLEY_SPEED_LIMIT_RAD_S, PULLEY_TORQUE_LIMIT_NM, ActuatorLimits
from cowalk.cable_differential import PulleyRatios
from cowalk.design_spec import DESIGN_ASSIST_FRACTION, DESIGN_MASS_KG, DesignLoad, design_load
from cowalk.pulley_ratio import (
    GAMMA_RANGE,
    PAPER_RATIOS,
    TIE_BREAK_TEXT,
    OptimalRegion,
    PulleyLoad,
    RatioEvaluation,
    cost_landscape,
    evaluate,
    optimize,
)
from server.api.deps import HeavyUser, HeavyWorkDep
from server.schemas.common import HEAVY_RESPONSES
from server.schemas.design import (
    AssistFraction,
    BodyMassKg,
    CostLandscapePublic,
    OptimalRegionPublic,
    PulleyLoadPublic,
    PulleyRatioDesignPublic,
    QdotLimRadS,
    RatioEvaluationPublic,
    RatioPoint,
    TauLimNm,
)

FloatArray = npt.NDArray[np.float64]

router = APIRouter(prefix="/design", tags=["design"])

"""The optimum the paper reports (Fig. 5)."""
LANDSCAPE_RANGE = (0.05, 4.0)
"""γ window of the landscape sent for display (the optimiser scans ``GAMMA_RANGE`` itself)."""
LANDSCAPE_POINTS = 80
"""Grid points per axis of the displayed landscape: 80 × 80 values."""
ZOOM_POINTS = 50
"""Grid points per axis of the landscape around the optimal region."""
ZOOM_MARGIN = 0.15
"""Least margin (ratio units) around the optimal region's bounding box in the zoomed landscape."""
DECIMALS = 4
CACHE_SIZE = 32

_optimiser_lock = threading.Lock()


def _r(value: float) -> float:
    return round(float(value), DECIMALS)


def _evaluation(evaluation: RatioEvaluation, region: OptimalRegion) -> RatioEvaluationPublic:
    def pulley(load: PulleyLoad) -> PulleyLoadPublic:
        return PulleyLoadPublic(
            peak_torque_nm=_r(load.peak_torque_nm),
            peak_speed_rad_s=_r(load.peak_speed_rad_s),
            nu_max=_r(load.nu_max),
        )

    return RatioEvaluationPublic(
        gamma_a=_r(evaluation.ratios.gamma_a),
        gamma_b=_r(evaluation.ratios.gamma_b),
        j=_r(evaluation.j),
        within_limits=evaluation.pulley_a.nu_max <= 1.0 and evaluation.pulley_b.nu_max <= 1.0,
        in_optimal_region=region.contains(evaluation.ratios),
        pulley_a=pulley(evaluation.pulley_a),
        pulley_b=pulley(evaluation.pulley_b),
    )


def _landscape(
    gamma_a: FloatArray, gamma_b: FloatArray, load: DesignLoad, limits: ActuatorLimits
) -> CostLandscapePublic:
    landscape = cost_landscape(gamma_a, gamma_b, load, limits)
    return CostLandscapePublic(
        gamma_a=np.round(gamma_a, DECIMALS).tolist(),
        gamma_b=np.round(gamma_b, DECIMALS).tolist(),
        j=np.round(landscape.j, DECIMALS).tolist(),
    )


def _zoom_axis(bounds: tuple[float, float]) -> FloatArray:
    """``ZOOM_POINTS`` values over the bounds widened by a margin, kept inside ``LANDSCAPE_RANGE``."""
    low, high = bounds
    margin = max(ZOOM_MARGIN, 0.25 * (high - low))
    axis: FloatArray = np.linspace(
        max(LANDSCAPE_RANGE[0], low - margin), min(LANDSCAPE_RANGE[1], high + margin), ZOOM_POINTS
    )
    return axis


def _region(region: OptimalRegion) -> OptimalRegionPublic:
    low, high = GAMMA_RANGE
    bounds = (*region.gamma_a, *region.gamma_b)
    return OptimalRegionPublic(
        gamma_a=(_r(region.gamma_a[0]), _r(region.gamma_a[1])),
        gamma_b=(_r(region.gamma_b[0]), _r(region.gamma_b[1])),
        tolerance=region.tolerance,
        grid_step=region.grid_step,
        n_points=region.n_points,
        at_scan_edge=any(b <= low or b >= high for b in bounds),
    )


@lru_cache(maxsize=CACHE_SIZE)
def pulley_ratio_design(
    tau_lim_nm: float, qdot_lim_rad_s: float, body_mass_kg: float, assist_fraction: float
) -> PulleyRatioDesignPublic:
    """The optimiser's result, the reference points and the display landscape for one input set.

    Args:
        tau_lim_nm: τ_lim in N·m.
        qdot_lim_rad_s: q̇_lim in rad/s.
        body_mass_kg: design user's body mass in kg.
        assist_fraction: assisted share of the moments, in (0, 1].

    Returns:
        The answer of ``GET /design/pulley-ratio``.
    """
    load = design_load(body_mass_kg, assist_fraction)
    limits = ActuatorLimits(torque_limit_nm=tau_lim_nm, speed_limit_rad_s=qdot_lim_rad_s)
    with _optimiser_lock:
        result = optimize(load, limits)
    region = result.optimal_region
    full = np.linspace(*LANDSCAPE_RANGE, LANDSCAPE_POINTS)
    return PulleyRatioDesignPublic(
        tau_lim_nm=tau_lim_nm,
        qdot_lim_rad_s=qdot_lim_rad_s,
        body_mass_kg=body_mass_kg,
        assist_fraction=assist_fraction,
        j_min=_r(result.j_min),
        j_floor=_r(result.j_floor),
        argmin=RatioPoint(gamma_a=_r(result.argmin.gamma_a), gamma_b=_r(result.argmin.gamma_b)),
        optimal_region=_region(region),
        chosen=_evaluation(result.chosen, region),
        tie_break=TIE_BREAK_TEXT,
        built=_evaluation(evaluate(PulleyRatios(), load, limits), region),
        paper=_evaluation(evaluate(PAPER_RATIOS, load, limits), region),
        landscape=_landscape(full, full, load, limits),
        landscape_zoom=_landscape(_zoom_axis(region.gamma_a), _zoom_axis(region.gamma_b), load, limits),
    )


@router.get("/pulley-ratio", responses=HEAVY_RESPONSES)
async def read_pulley_ratio_design(
    user: HeavyUser,
    heavy: HeavyWorkDep,
    tau_lim_nm: Annotated[TauLimNm, Query()] = PULLEY_TORQUE_LIMIT_NM,
    qdot_lim_rad_s: Annotated[QdotLimRadS, Query()] = PULLEY_SPEED_LIMIT_RAD_S,
    body_mass_kg: Annotated[BodyMassKg, Query()] = DESIGN_MASS_KG,
    assist_fraction: Annotated[AssistFraction, Query()] = DESIGN_ASSIST_FRACTION,
) -> PulleyRatioDesignPublic:
    """J(γa, γb) on an 80 × 80 grid and 50 × 50 around the optimum, J* and its optimal region, the
    tie-broken choice and the loads of the chosen, built (1.86, 0.64) and paper (1.88, 0.67) ratios
    (any logged-in role; computed on the heavy-work executor: 429 past the user's rate limit, 503 when
    its queue is full)."""
    return await heavy.run(
        pulley_ratio_design, tau_lim_nm, qdot_lim_rad_s, body_mass_kg, assist_fraction, user_id=user.id
    )
