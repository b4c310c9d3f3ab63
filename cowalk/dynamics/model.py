"""The equations of motion ``M q̈ + C q̇ + G + S + F = τ`` (Eq. 10) and the pulley form of Eq. 15-17.

Python-level API on ``BodyParameters``: it checks shapes, then calls the numba kernels. For the 1 kHz
path use ``cowalk.dynamics.integrator.step`` with ``BodyParameters.as_array()`` instead.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from cowalk.dynamics import _generated as gen
from cowalk.dynamics import kernels
from cowalk.dynamics.coordinates import JOINTS, PULLEYS, as_vector
from cowalk.dynamics.parameters import BodyParameters

FloatArray = npt.NDArray[np.float64]
N = gen.NUM_DOF


def mass_matrix(q: npt.ArrayLike, params: BodyParameters) -> FloatArray:
    """Inertia matrix M(q) of Eq. 10.

    Args:
        q: generalised coordinates (9,) in rad.
        params: combined bodies.

    Returns:
        (9, 9) symmetric positive definite matrix in kg·m².
    """
    out = np.empty((N, N))
    gen.fill_mass_matrix(as_vector(q, N, "q"), params.as_array(), out)
    return out


def coriolis_forces(q: npt.ArrayLike, qd: npt.ArrayLike, params: BodyParameters) -> FloatArray:
    """Coriolis-centrifugal vector C(q, q̇) q̇ of Eq. 10 in N·m (9,)."""
    out = np.empty(N)
    gen.fill_coriolis(as_vector(q, N, "q"), as_vector(qd, N, "qd"), params.as_array(), out)
    return out


def gravity_forces(q: npt.ArrayLike, params: BodyParameters) -> FloatArray:
    """Gravity vector G(q) = ∂V_g/∂q of Eq. 10 in N·m (9,)."""
    out = np.empty(N)
    gen.fill_gravity(as_vector(q, N, "q"), params.as_array(), out)
    return out


def bias_forces(q: npt.ArrayLike, qd: npt.ArrayLike, params: BodyParameters) -> FloatArray:
    """C(q, q̇) q̇ + G(q) of Eq. 10 in N·m (9,); belts and friction are separate (S, F)."""
    return coriolis_forces(q, qd, params) + gravity_forces(q, params)


def belt_torques(q: npt.ArrayLike, params: BodyParameters) -> FloatArray:
    """Belt compliance torques S(q) = ∂V_belt/∂q of Eq. 10 in N·m (9,).

    Zero when every pulley sits where Eq. 18 puts it for the joints (rigid belts).
    """
    out = np.zeros(N)
    kernels.add_belt_torques(as_vector(q, N, "q"), params.as_array(), out)
    return out


def friction_torques(qd: npt.ArrayLike, params: BodyParameters) -> FloatArray:
    """Friction F(q̇) of Eq. 10 in N·m (9,): Eq. 26 on pulleys, viscous on hips and knees."""
    out = np.zeros(N)
    kernels.add_friction_torques(as_vector(qd, N, "qd"), params.as_array(), out)
    return out


def forward_dynamics(
    q: npt.ArrayLike, qd: npt.ArrayLike, tau: npt.ArrayLike, params: BodyParameters
) -> FloatArray:
    """Accelerations q̈ = M⁻¹ (τ − C q̇ − G − S − F) of Eq. 10.

    Args:
        q: generalised coordinates (9,) in rad.
        qd: generalised velocities (9,) in rad/s.
        tau: generalised input torques (9,) in N·m: τ_j (0-4) from the wearer and
            disturbances, τ_p (5-8) from the actuators.
        params: combined bodies.

    Returns:
        (9,) accelerations in rad/s².
    """
    return kernels.accelerations(
        as_vector(q, N, "q"), as_vector(qd, N, "qd"), as_vector(tau, N, "tau"), params.as_array()
    )


def kinetic_energy(q: npt.ArrayLike, qd: npt.ArrayLike, params: BodyParameters) -> float:
    """Kinetic energy ½ q̇ᵀ M q̇ in J."""
    return float(kernels.kinetic_energy(as_vector(q, N, "q"), as_vector(qd, N, "qd"), params.as_array()))


def potential_energy(q: npt.ArrayLike, params: BodyParameters) -> float:
    """Gravity (datum at the stance ankle) plus belt potential in J."""
    q_arr = as_vector(q, N, "q")
    p = params.as_array()
    return float(gen.gravity_potential(q_arr, p) + kernels.belt_potential(q_arr, p))


def total_energy(q: npt.ArrayLike, qd: npt.ArrayLike, params: BodyParameters) -> float:
    """Kinetic + gravitational + belt potential energy in J (conserved without friction and τ)."""
    return kinetic_energy(q, qd, params) + potential_energy(q, params)


def pulley_joint_coupling(q: npt.ArrayLike, params: BodyParameters) -> FloatArray:
    """M_pj M_jj⁻¹ of Eq. 14-17 (4, 5): maps joint-side forces to the pulley equation."""
    mass = mass_matrix(q, params)
    return np.asarray(np.linalg.solve(mass[JOINTS, JOINTS], mass[JOINTS, PULLEYS]).T, np.float64)


def pulley_inertia_lambda(q: npt.ArrayLike, params: BodyParameters) -> FloatArray:
    """Λ = M_pp − M_pj M_jj⁻¹ M_jp (Eq. 15), the pulleys' effective inertia, (4, 4) in kg·m²."""
    mass = mass_matrix(q, params)
    coupling = np.linalg.solve(mass[JOINTS, JOINTS], mass[JOINTS, PULLEYS]).T
    schur: FloatArray = mass[PULLEYS, PULLEYS] - coupling @ mass[JOINTS, PULLEYS]
    return 0.5 * (schur + schur.T)


def pulley_bias_xi(q: npt.ArrayLike, qd: npt.ArrayLike, params: BodyParameters) -> FloatArray:
    """Ξ = −M_pj M_jj⁻¹ (C_j + G_j + S_j + F_j) + S_p + F_p (Eq. 16), (4,) in N·m.

    With Λ it gives the pulley dynamics ``Λ q̈_p + Ξ = τ_p − M_pj M_jj⁻¹ τ_j`` (Eq. 17).
    """
    forces = bias_forces(q, qd, params) + belt_torques(q, params) + friction_torques(qd, params)
    coupling = pulley_joint_coupling(q, params)
    return -coupling @ forces[JOINTS] + forces[PULLEYS]
