"""Design specification of the orthosis from Winter's stride (paper §II.A).

Winter's 56.7 kg subject's moments are scaled linearly to the design user's mass, and the orthosis
provides a fraction of them: 100 kg and 60 % give hip 57.57 N·m and knee 40.0 N·m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from cowalk.errors import ParameterError
from cowalk.winter_data import WINTER_SUBJECT_MASS_KG, WinterStride, winter_stride

FloatArray = npt.NDArray[np.float64]

DESIGN_MASS_KG = 100.0
"""Body mass of the heaviest user the device is designed for (paper §II.A)."""
DESIGN_ASSIST_FRACTION = 0.6
"""Share of the joint moments the device provides at the design point (paper §II.A)."""


@dataclass(frozen=True)
class StrideMaxima:
    """Peak absolute joint moments and speeds over one stride, heel strike to heel strike.

    Attributes:
        hip_moment_max_nm, knee_moment_max_nm: peak |moment| of Winter's subject in N·m.
        hip_speed_max_rad_s, knee_speed_max_rad_s: peak |angular velocity| in rad/s.
    """

    hip_moment_max_nm: float
    knee_moment_max_nm: float
    hip_speed_max_rad_s: float
    knee_speed_max_rad_s: float


@dataclass(frozen=True)
class DesignSpec:
    """The torques the orthosis must produce at each joint.

    Attributes:
        maxima: Winter's stride maxima the spec is scaled from.
        mass_kg: design user's body mass in kg.
        assist_fraction: share of the joint moments the device provides, 0-1.
        hip_spec_nm, knee_spec_nm: required peak joint torque in N·m.
    """

    maxima: StrideMaxima
    mass_kg: float
    assist_fraction: float
    hip_spec_nm: float
    knee_spec_nm: float


@dataclass(frozen=True)
class DesignLoad:
    """The joint speed and torque trajectories the actuators must cover, sample by sample over a stride.

    Speeds are Winter's (the design is for his cadence); torques are his moments scaled to the design
    user and the assistance fraction.

    Attributes:
        hip_speed_rad_s, knee_speed_rad_s: joint angular velocity in rad/s.
        hip_torque_nm, knee_torque_nm: joint torque the device provides in N·m.
    """

    hip_speed_rad_s: FloatArray
    knee_speed_rad_s: FloatArray
    hip_torque_nm: FloatArray
    knee_torque_nm: FloatArray


def _check(mass_kg: float, assist_fraction: float) -> None:
    if not np.isfinite(mass_kg) or mass_kg <= 0.0:
        raise ParameterError(f"mass must be a finite number of kg > 0, got {mass_kg!r}")
    if not np.isfinite(assist_fraction) or not 0.0 < assist_fraction <= 1.0:
        raise ParameterError(f"assist fraction must be in (0, 1], got {assist_fraction!r}")


def stride_maxima(stride: WinterStride | None = None) -> StrideMaxima:
    """Peak |moment| and |speed| per joint over frames 28-97.

    Args:
        stride: the table; Winter's by default.

    Returns:
        The maxima: 54.4 / 37.8 N·m and 3.49 / 7.37 rad/s for Winter's table.
    """
    stride = stride or winter_stride()
    return StrideMaxima(
        hip_moment_max_nm=float(np.max(np.abs(stride.hip_moment_nm))),
        knee_moment_max_nm=float(np.max(np.abs(stride.knee_moment_nm))),
        hip_speed_max_rad_s=float(np.max(np.abs(stride.hip_vel_rad_s))),
        knee_speed_max_rad_s=float(np.max(np.abs(stride.knee_vel_rad_s))),
    )


def design_spec(
    mass_kg: float = DESIGN_MASS_KG, assist_fraction: float = DESIGN_ASSIST_FRACTION
) -> DesignSpec:
    """The design torques: Winter's maxima × (mass / 56.7 kg) × assist fraction.

    Args:
        mass_kg: design user's body mass in kg.
        assist_fraction: share of the moments the device provides, in (0, 1].

    Returns:
        The spec (57.57 / 40.0 N·m at the defaults).

    Raises:
        ParameterError: mass or fraction out of range.
    """
    _check(mass_kg, assist_fraction)
    maxima = stride_maxima()
    scale = mass_kg / WINTER_SUBJECT_MASS_KG * assist_fraction
    return DesignSpec(
        maxima=maxima,
        mass_kg=mass_kg,
        assist_fraction=assist_fraction,
        hip_spec_nm=maxima.hip_moment_max_nm * scale,
        knee_spec_nm=maxima.knee_moment_max_nm * scale,
    )


def design_load(
    mass_kg: float = DESIGN_MASS_KG, assist_fraction: float = DESIGN_ASSIST_FRACTION
) -> DesignLoad:
    """Joint speed and torque trajectories over Winter's stride for the design user.

    Args:
        mass_kg: design user's body mass in kg.
        assist_fraction: share of the moments the device provides, in (0, 1].

    Returns:
        70 samples, frames 28-97.

    Raises:
        ParameterError: mass or fraction out of range.
    """
    _check(mass_kg, assist_fraction)
    stride = winter_stride()
    scale = mass_kg / WINTER_SUBJECT_MASS_KG * assist_fraction
    return DesignLoad(
        hip_speed_rad_s=stride.hip_vel_rad_s,
        knee_speed_rad_s=stride.knee_vel_rad_s,
        hip_torque_nm=stride.hip_moment_nm * scale,
        knee_torque_nm=stride.knee_moment_nm * scale,
    )
