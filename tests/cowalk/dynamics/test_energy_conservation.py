"""Passivity of the model: energy is conserved without friction and inputs, and friction only dissipates."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from cowalk.dynamics import kernels
from cowalk.dynamics.integrator import rollout
from cowalk.dynamics.model import potential_energy
from cowalk.dynamics.parameters import default_body_parameters

FloatArray = npt.NDArray[np.float64]
FRICTIONLESS = default_body_parameters().without_friction()


def _stretched_state(q_joints: list[float], qd_joints: list[float]) -> FloatArray:
    """A state with the given joint coordinates/rates and a few centiradians of belt stretch."""
    q = np.zeros(9)
    q[:5] = q_joints
    q[5] = q[1] - 1.86 * q[2] + 0.03
    q[6] = q[1] + 0.64 * q[2] - 0.02
    q[7] = q[3] - 1.86 * q[4]
    q[8] = q[3] + 0.64 * q[4] + 0.02
    qd = np.zeros(9)
    qd[:5] = qd_joints
    return np.concatenate([q, qd])


def _energies(states: FloatArray, p: FloatArray) -> FloatArray:
    return np.array([kernels.total_energy(s[:9], s[9:], p) for s in states])


def test_energy_drifts_less_than_a_thousandth_over_ten_seconds_of_falling_through() -> None:
    # Gravity on, friction and inputs off, no ground: from a walking pose the body falls past the
    # ankle and swings chaotically (peak kinetic energy ≈ 1.2 kJ); a 0.5 ms RK4 step keeps the drift
    # ~2e-5 of the initial energy (datum at the stance ankle, E0 ≈ 600 J).
    p = FRICTIONLESS.as_array()
    start = _stretched_state([0.05, 0.3, 0.1, -0.2, 0.4], [0.1, -0.5, 0.3, 1.0, -1.0])
    states = rollout(start, np.zeros(9), 5e-4, 20_000, p)
    energy = _energies(states[::10], p)
    assert np.max(np.abs(energy - energy[0])) < 1e-3 * abs(energy[0])
    assert np.max(np.abs(states[:, 9:])) > 10.0  # the motion really is violent


def test_energy_of_a_swinging_hanging_chain_is_kept_at_the_simulators_1_ms_step() -> None:
    p = FRICTIONLESS.as_array()
    start = _stretched_state([np.pi + 0.4, 0.3, 0.5, -0.2, 0.6], [0.5, -1.0, 2.0, 1.0, -1.0])
    hanging = np.zeros(9)
    hanging[0] = np.pi
    swing_energy = kernels.total_energy(start[:9], start[9:], p) - potential_energy(hanging, FRICTIONLESS)
    states = rollout(start, np.zeros(9), 1e-3, 10_000, p)
    energy = _energies(states[::5], p)
    assert np.max(np.abs(energy - energy[0])) < 1e-3 * swing_energy


def test_friction_never_adds_energy() -> None:
    params = default_body_parameters()
    p = params.as_array()
    start = _stretched_state([np.pi + 0.4, 0.3, 0.5, -0.2, 0.6], [0.5, -1.0, 2.0, 1.0, -1.0])
    states = rollout(start, np.zeros(9), 1e-3, 2_000, p)
    energy = _energies(states, p)
    assert np.all(np.diff(energy) < 1e-9)
    assert energy[-1] < energy[0] - 1.0
