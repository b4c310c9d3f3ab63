"""Heel strike: the swing foot lands, the legs swap roles, the new stance ankle becomes the pivot.

Because ``q_u`` is the torso's *absolute* angle and all other coordinates are relative (Eq. 2-3), the
relabelling is a pure permutation: the stance and swing hip, knee and pulley coordinates trade places
and ``q_u`` stays. Every absolute segment angle is then unchanged (the torso keeps its angle, the old
swing thigh becomes the new stance thigh at the same angle, ...). The caller moves its world frame to
the old swing ankle (``forward_kinematics(q, params).ankle_swing_m`` before the swap).

Two velocity maps are offered:

* ``heel_strike_swap``: relabel velocities too. Absolute angular rates are kept, so every point's
  velocity changes by minus the swing ankle's pre-impact velocity; exact when the foot lands at rest.
* ``heel_strike_impact``: a perfectly inelastic (plastic, no-slip) impact of the swing foot
  (Hurmuzlu-Marghitu / Westervelt-Grizzle): on the model with a free stance ankle, solve
  ``M_e (q̇⁺ − q̇⁻) = E₂ᵀ λ`` with ``E₂ q̇⁺ = 0`` (the landing ankle stops), then relabel. It conserves
  angular momentum about the landing point and loses kinetic energy; the belts, being springs, pass
  no impulse, so each pulley's absolute rate is conserved. The old stance foot is assumed to leave
  the ground (no impulse on it).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from cowalk.dynamics import _generated as gen
from cowalk.dynamics.coordinates import as_vector
from cowalk.dynamics.model import mass_matrix
from cowalk.dynamics.parameters import BodyParameters

FloatArray = npt.NDArray[np.float64]
N = gen.NUM_DOF

SWAP_PERMUTATION = np.array([0, 3, 4, 1, 2, 7, 8, 5, 6])
"""New coordinate i = old coordinate ``SWAP_PERMUTATION[i]`` (stance ↔ swing; an involution)."""


def heel_strike_swap(q: npt.ArrayLike, qd: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Relabel stance and swing legs, keeping every absolute angle and angular rate.

    Args:
        q: generalised coordinates (9,) in rad.
        qd: generalised velocities (9,) in rad/s.

    Returns:
        ``(q, q̇)`` with the legs swapped; applying it twice gives the input back.
    """
    q_arr = as_vector(q, N, "q")
    qd_arr = as_vector(qd, N, "qd")
    return q_arr[SWAP_PERMUTATION], qd_arr[SWAP_PERMUTATION]


def extended_mass_matrix(q: npt.ArrayLike, params: BodyParameters) -> FloatArray:
    """Mass matrix (11, 11) of the model with a free stance ankle ``[q, x_ankle, y_ankle]``.

    ``[[M, Σ m Jᵀ], [Σ m J, m_total I₂]]``: the body velocities are ``v_ankle + J_b q̇``.
    """
    q_arr = as_vector(q, N, "q")
    p = params.as_array()
    jacobians = gen.body_com_jacobians(q_arr, p)
    masses = np.array(
        [
            params.torso_mass_kg,
            params.thigh_mass_kg,
            params.shank_mass_kg,
            params.thigh_mass_kg,
            params.shank_mass_kg,
            params.hip_point_mass_kg,
        ]
    )
    momentum = np.einsum("b,bij->ij", masses, jacobians)
    out = np.zeros((N + 2, N + 2))
    out[:N, :N] = mass_matrix(q_arr, params)
    out[N:, :N] = momentum
    out[:N, N:] = momentum.T
    out[N:, N:] = np.eye(2) * float(np.sum(masses))
    return out


def heel_strike_impact(
    q: npt.ArrayLike, qd: npt.ArrayLike, params: BodyParameters
) -> tuple[FloatArray, FloatArray]:
    """Perfectly inelastic landing of the swing foot, then the stance/swing relabelling.

    Args:
        q: pre-impact coordinates (9,) in rad (the swing ankle is at the ground).
        qd: pre-impact velocities (9,) in rad/s.
        params: combined bodies.

    Returns:
        Post-impact ``(q, q̇)`` with the legs swapped; the new stance ankle is at rest.
    """
    q_arr = as_vector(q, N, "q")
    qd_arr = as_vector(qd, N, "qd")
    extended = extended_mass_matrix(q_arr, params)
    constraint = np.hstack([gen.swing_ankle_jacobian(q_arr, params.as_array()), np.eye(2)])
    kkt = np.zeros((N + 4, N + 4))
    kkt[: N + 2, : N + 2] = extended
    kkt[: N + 2, N + 2 :] = -constraint.T
    kkt[N + 2 :, : N + 2] = constraint
    rhs = np.zeros(N + 4)
    rhs[: N + 2] = extended[:, :N] @ qd_arr
    solution = np.linalg.solve(kkt, rhs)
    return heel_strike_swap(q_arr, solution[:N])
