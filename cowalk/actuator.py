"""Actuator of one driving pulley: limits and drive train (paper §II.D, Table 1)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cowalk.cable_differential import GAMMA_A_BUILT, GAMMA_B_BUILT
from cowalk.errors import ParameterError

DRIVE_RATIO = 102.0
"""Motor turns per pulley turn: harmonic drive CSD-17-50 (51:1) times a 2:1 belt."""
PULLEY_TORQUE_LIMIT_NM = 31.25
"""τ_lim of one driving pulley in N·m; the paper's 78.12 N·m knee maximum is (1.86 + 0.64) · 31.25."""
KNEE_TORQUE_MAX_NM = (GAMMA_A_BUILT + GAMMA_B_BUILT) * PULLEY_TORQUE_LIMIT_NM
"""The built device's largest knee torque, τ_a = −τ_b = τ_lim: 78.125 N·m (paper Table 1: 78.12)."""
HIP_TORQUE_MAX_NM = 62.0
"""The device's largest hip torque as the paper's Table 1 states it (2·τ_lim = 62.5 N·m by Eq. 5)."""
PULLEY_SPEED_LIMIT_RAD_S = 15.0
"""q̇_lim of one driving pulley. Not in the paper; the optimum of Eq. 7 needs q̇_lim ≳ 14 rad/s."""


@dataclass(frozen=True)
class ActuatorLimits:
    """Torque and speed limits of one driving pulley's actuator.

    Attributes:
        torque_limit_nm: τ_lim, the largest pulley torque in N·m.
        speed_limit_rad_s: q̇_lim, the largest pulley speed in rad/s.
    """

    torque_limit_nm: float = PULLEY_TORQUE_LIMIT_NM
    speed_limit_rad_s: float = PULLEY_SPEED_LIMIT_RAD_S

    def __post_init__(self) -> None:
        for name in ("torque_limit_nm", "speed_limit_rad_s"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0.0:
                raise ParameterError(f"{name} must be a finite number > 0, got {value!r}")
