"""Cable-differential mechanism: joint <-> pulley maps for angle, velocity, torque (paper Eq. 1-5, 18, 21-25).

Conventions (paper §II.B): flexion positive; pulley angles ``q_a``, ``q_b`` are measured relative to the
torso; ``gamma_a`` = r_A / r_C and ``gamma_b`` = r_B / r_C. Pulley A turns with pulley C (single-sided
belt), pulley B against it (double-sided belt).

Every map is linear, so the same function maps angles (rad), velocities (rad/s) and accelerations
(rad/s²). Inputs broadcast as numpy arrays.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from cowalk.errors import ParameterError

FloatArray = npt.NDArray[np.float64]
ArrayLike = float | FloatArray

GAMMA_A_BUILT = 1.86
"""Pulley ratio r_A / r_C of the built device (paper §II.D)."""
GAMMA_B_BUILT = 0.64
"""Pulley ratio r_B / r_C of the built device (paper §II.D)."""


@dataclass(frozen=True)
class PulleyRatios:
    """The two radius ratios of one leg's cable differential.

    Attributes:
        gamma_a: radius of driving pulley A over driven pulley C (dimensionless, > 0).
        gamma_b: radius of driving pulley B over driven pulley C (dimensionless, > 0).
    """

    gamma_a: float = GAMMA_A_BUILT
    gamma_b: float = GAMMA_B_BUILT

    def __post_init__(self) -> None:
        for name in ("gamma_a", "gamma_b"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0.0:
                raise ParameterError(f"{name} must be a finite number > 0, got {value!r}")

    @property
    def pulley_from_joint(self) -> FloatArray:
        """2x2 matrix of Eq. 18/22: ``[q_a, q_b] = P @ [q_h, q_k]``."""
        return np.array([[1.0, -self.gamma_a], [1.0, self.gamma_b]])

    @property
    def joint_from_pulley(self) -> FloatArray:
        """2x2 matrix of Eq. 4: ``[q_h, q_k] = P⁻¹ @ [q_a, q_b]``."""
        total = self.gamma_a + self.gamma_b
        return np.array([[self.gamma_b, self.gamma_a], [-1.0, 1.0]]) / total

    @property
    def joint_torque_from_pulley_torque(self) -> FloatArray:
        """2x2 matrix of Eq. 5/25: ``[τ_h, τ_k] = Pᵀ @ [τ_a, τ_b]`` (virtual work)."""
        return self.pulley_from_joint.T

    @property
    def pulley_torque_from_joint_torque(self) -> FloatArray:
        """2x2 inverse of Eq. 5: ``[τ_a, τ_b] = P⁻ᵀ @ [τ_h, τ_k]``."""
        return self.joint_from_pulley.T

    @property
    def knee_torque_max_factor(self) -> float:
        """Largest knee torque over one pulley's torque limit: ``γa + γb`` (τ_a = -τ_b = τ_lim)."""
        return self.gamma_a + self.gamma_b


def pulley_from_joint(hip: ArrayLike, knee: ArrayLike, ratios: PulleyRatios) -> tuple[FloatArray, FloatArray]:
    """Pulley angles (or velocities, accelerations) from joint ones, Eq. 18/22.

    Args:
        hip: hip flexion angle q_h in rad (or its derivative).
        knee: knee flexion angle q_k in rad (or its derivative).
        ratios: the leg's pulley ratios.

    Returns:
        ``(q_a, q_b)`` in the unit of the input: ``q_a = q_h − γa·q_k``, ``q_b = q_h + γb·q_k``.
    """
    hip_arr = np.asarray(hip, dtype=np.float64)
    knee_arr = np.asarray(knee, dtype=np.float64)
    return hip_arr - ratios.gamma_a * knee_arr, hip_arr + ratios.gamma_b * knee_arr


def joint_from_pulley(
    pulley_a: ArrayLike, pulley_b: ArrayLike, ratios: PulleyRatios
) -> tuple[FloatArray, FloatArray]:
    """Joint angles (or velocities, accelerations) implied by rigid belts, Eq. 4.

    Args:
        pulley_a: pulley A angle q_a relative to the torso in rad (or its derivative).
        pulley_b: pulley B angle q_b relative to the torso in rad (or its derivative).
        ratios: the leg's pulley ratios.

    Returns:
        ``(q_h, q_k)`` in the unit of the input.
    """
    a = np.asarray(pulley_a, dtype=np.float64)
    b = np.asarray(pulley_b, dtype=np.float64)
    total = ratios.gamma_a + ratios.gamma_b
    return (ratios.gamma_b * a + ratios.gamma_a * b) / total, (b - a) / total


def joint_torque_from_pulley_torque(
    torque_a_nm: ArrayLike, torque_b_nm: ArrayLike, ratios: PulleyRatios
) -> tuple[FloatArray, FloatArray]:
    """Hip and knee flexion torques produced by pulley torques, Eq. 5/25.

    Args:
        torque_a_nm: torque on pulley A in N·m.
        torque_b_nm: torque on pulley B in N·m.
        ratios: the leg's pulley ratios.

    Returns:
        ``(τ_h, τ_k)`` in N·m: ``τ_h = τ_a + τ_b``, ``τ_k = −γa·τ_a + γb·τ_b``.
    """
    a = np.asarray(torque_a_nm, dtype=np.float64)
    b = np.asarray(torque_b_nm, dtype=np.float64)
    return a + b, -ratios.gamma_a * a + ratios.gamma_b * b


def pulley_torque_from_joint_torque(
    hip_torque_nm: ArrayLike, knee_torque_nm: ArrayLike, ratios: PulleyRatios
) -> tuple[FloatArray, FloatArray]:
    """Pulley torques needed for given hip and knee torques (inverse of Eq. 5).

    Args:
        hip_torque_nm: hip flexion torque τ_h in N·m.
        knee_torque_nm: knee flexion torque τ_k in N·m.
        ratios: the leg's pulley ratios.

    Returns:
        ``(τ_a, τ_b)`` in N·m: ``τ_a = (γb·τ_h − τ_k)/(γa+γb)``, ``τ_b = (γa·τ_h + τ_k)/(γa+γb)``.
    """
    hip_arr = np.asarray(hip_torque_nm, dtype=np.float64)
    knee_arr = np.asarray(knee_torque_nm, dtype=np.float64)
    total = ratios.gamma_a + ratios.gamma_b
    return (
        (ratios.gamma_b * hip_arr - knee_arr) / total,
        (ratios.gamma_a * hip_arr + knee_arr) / total,
    )


def belt_stretch_rad(
    pulley_a: ArrayLike,
    pulley_b: ArrayLike,
    hip: ArrayLike,
    knee: ArrayLike,
    ratios: PulleyRatios,
) -> tuple[FloatArray, FloatArray]:
    """Stretch of belts A and B: pulley angle minus the angle the joints imply (Eq. 18), in rad.

    Args:
        pulley_a: pulley A angle q_a in rad.
        pulley_b: pulley B angle q_b in rad.
        hip: hip flexion angle q_h in rad.
        knee: knee flexion angle q_k in rad.
        ratios: the leg's pulley ratios.

    Returns:
        ``(q_a − (q_h − γa·q_k), q_b − (q_h + γb·q_k))``; zero when belts are rigid.
    """
    implied_a, implied_b = pulley_from_joint(hip, knee, ratios)
    return np.asarray(pulley_a, dtype=np.float64) - implied_a, np.asarray(
        pulley_b, dtype=np.float64
    ) - implied_b
