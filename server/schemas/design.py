"""Pulley-ratio design models (paper §II.C, Eq. 6-8): limits in, cost landscape and optimum out."""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, Field

TAU_LIM_MIN_NM = 5.0
TAU_LIM_MAX_NM = 100.0
QDOT_LIM_MIN_RAD_S = 5.0
"""Below ~5 rad/s the optimiser's 0.001 refined grid is coarser than its J tolerance (see the route)."""
QDOT_LIM_MAX_RAD_S = 50.0
BODY_MASS_MIN_KG = 30.0
BODY_MASS_MAX_KG = 150.0
ASSIST_FRACTION_MIN = 0.1

TauLimNm = Annotated[
    float,
    Field(
        ge=TAU_LIM_MIN_NM,
        le=TAU_LIM_MAX_NM,
        allow_inf_nan=False,
        description="τ_lim: torque limit of one driving pulley in N·m.",
    ),
]
QdotLimRadS = Annotated[
    float,
    Field(
        ge=QDOT_LIM_MIN_RAD_S,
        le=QDOT_LIM_MAX_RAD_S,
        allow_inf_nan=False,
        description="q̇_lim: speed limit of one driving pulley in rad/s.",
    ),
]
BodyMassKg = Annotated[
    float,
    Field(
        ge=BODY_MASS_MIN_KG,
        le=BODY_MASS_MAX_KG,
        allow_inf_nan=False,
        description="Body mass of the design user in kg (Winter's moments are scaled to it).",
    ),
]
AssistFraction = Annotated[
    float,
    Field(
        ge=ASSIST_FRACTION_MIN,
        le=1.0,
        allow_inf_nan=False,
        description="Share of the joint moments the device provides, 0.1-1.",
    ),
]


class RatioPoint(BaseModel):
    """A pair of pulley ratios."""

    gamma_a: float = Field(description="γa = r_A / r_C (dimensionless).")
    gamma_b: float = Field(description="γb = r_B / r_C (dimensionless).")


class PulleyLoadPublic(BaseModel):
    """Peak load of one driving pulley over the design stride."""

    peak_torque_nm: float = Field(description="max_t |τ| in N·m.")
    peak_speed_rad_s: float = Field(description="max_t |q̇| in rad/s.")
    nu_max: float = Field(description="max_t ‖ν‖∞: the larger normalised peak (1 = at a limit).")


class RatioEvaluationPublic(BaseModel):
    """The actuator loads one pair of ratios gives."""

    gamma_a: float = Field(description="γa (dimensionless).")
    gamma_b: float = Field(description="γb (dimensionless).")
    j: float = Field(description="J = ‖ν_a‖∞^max + ‖ν_b‖∞^max (Eq. 8, dimensionless).")
    within_limits: bool = Field(description="Both pulleys stay within τ_lim and q̇_lim (ν_max ≤ 1).")
    in_optimal_region: bool = Field(description="The pair lies inside the optimal region's bounding box.")
    pulley_a: PulleyLoadPublic
    pulley_b: PulleyLoadPublic


class OptimalRegionPublic(BaseModel):
    """Bounding box of the ratio pairs whose J is within ``tolerance`` of J*."""

    gamma_a: tuple[float, float] = Field(description="(low, high) of γa.")
    gamma_b: tuple[float, float] = Field(description="(low, high) of γb.")
    tolerance: float = Field(description="J tolerance defining the region (dimensionless).")
    grid_step: float = Field(description="Resolution of the bounds (ratio units).")
    n_points: int = Field(description="Refined grid points inside the region.")
    at_scan_edge: bool = Field(description="The region reaches the edge of the scanned γ range.")


class CostLandscapePublic(BaseModel):
    """J over a rectangular grid of ratios (paper Fig. 5), rounded for display."""

    gamma_a: list[float] = Field(description="Grid values of γa, ascending (Na).")
    gamma_b: list[float] = Field(description="Grid values of γb, ascending (Nb).")
    j: list[list[float]] = Field(description="J at (γa[i], γb[k]) as j[i][k], shape Na × Nb.")


class PulleyRatioDesignPublic(BaseModel):
    """The pulley-ratio optimiser's answer for one set of limits and one design load."""

    tau_lim_nm: float = Field(description="τ_lim used, N·m.")
    qdot_lim_rad_s: float = Field(description="q̇_lim used, rad/s.")
    body_mass_kg: float = Field(description="Design user's body mass used, kg.")
    assist_fraction: float = Field(description="Assisted share of the moments used, 0-1.")
    j_min: float = Field(description="J*, the lowest cost found (dimensionless).")
    j_floor: float = Field(description="max|τ_h| / τ_lim: a lower bound no ratios can beat.")
    argmin: RatioPoint = Field(description="Where J* was found (polished).")
    optimal_region: OptimalRegionPublic
    chosen: RatioEvaluationPublic = Field(description="The pair the stated tie-break picks.")
    tie_break: str = Field(description="How one pair is chosen from the optimal region.")
    built: RatioEvaluationPublic = Field(description="The built device's ratios (1.86, 0.64).")
    paper: RatioEvaluationPublic = Field(description="The paper's optimum (1.88, 0.67).")
    landscape: CostLandscapePublic = Field(description="J over γa, γb in 0.05-4.0 (80 × 80).")
    landscape_zoom: CostLandscapePublic = Field(
        description="J around the optimal region's bounding box, with a margin (50 × 50)."
    )
