"""Heel strike: relabelling keeps absolute angles; the plastic impact conserves angular momentum."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from cowalk.dynamics import _generated as gen
from cowalk.dynamics.coordinates import ABSOLUTE_FROM_GENERALISED, absolute_angles_rad
from cowalk.dynamics.heel_strike import heel_strike_impact, heel_strike_swap
from cowalk.dynamics.kinematics import forward_kinematics, swing_ankle_velocity
from cowalk.dynamics.model import belt_torques, kinetic_energy
from cowalk.dynamics.parameters import BodyParameters, default_body_parameters

FloatArray = npt.NDArray[np.float64]
PARAMS = default_body_parameters()
ANGLES = arrays(np.float64, 9, elements=st.floats(-2.0, 2.0))
RATES = arrays(np.float64, 9, elements=st.floats(-5.0, 5.0))
FAST = settings(max_examples=40, deadline=None)
# Rows of absolute_angles_rad that trade places at heel strike; the torso stays.
STANCE_ROWS = [1, 2, 5, 6]
SWING_ROWS = [3, 4, 7, 8]


@FAST
@given(ANGLES, RATES)
def test_swap_keeps_every_absolute_segment_angle_and_rate(q: FloatArray, qd: FloatArray) -> None:
    new_q, new_qd = heel_strike_swap(q, qd)
    before, after = absolute_angles_rad(q), absolute_angles_rad(new_q)
    assert after[0] == before[0]
    np.testing.assert_allclose(after[STANCE_ROWS], before[SWING_ROWS], atol=1e-12)
    np.testing.assert_allclose(after[SWING_ROWS], before[STANCE_ROWS], atol=1e-12)
    rates_before = ABSOLUTE_FROM_GENERALISED @ qd
    rates_after = ABSOLUTE_FROM_GENERALISED @ new_qd
    np.testing.assert_allclose(rates_after[STANCE_ROWS], rates_before[SWING_ROWS], atol=1e-12)


@FAST
@given(ANGLES, RATES)
def test_swapping_twice_is_the_identity(q: FloatArray, qd: FloatArray) -> None:
    twice_q, twice_qd = heel_strike_swap(*heel_strike_swap(q, qd))
    np.testing.assert_array_equal(twice_q, q)
    np.testing.assert_array_equal(twice_qd, qd)


@FAST
@given(ANGLES)
def test_swap_moves_each_legs_belt_stretch_with_the_leg(q: FloatArray) -> None:
    new_q, _ = heel_strike_swap(q, np.zeros(9))
    before, after = belt_torques(q, PARAMS), belt_torques(new_q, PARAMS)
    np.testing.assert_allclose(after[[1, 2, 5, 6]], before[[3, 4, 7, 8]], atol=1e-12)


def test_swap_makes_the_old_swing_ankle_the_pivot_with_the_hip_above_it() -> None:
    q = np.array([-0.05, 0.35, 0.05, -0.25, 0.1, 0, 0, 0, 0])
    pose = forward_kinematics(q, PARAMS)
    new_pose = forward_kinematics(heel_strike_swap(q, np.zeros(9))[0], PARAMS)
    # Same rigid configuration seen from the new pivot: every point shifts by −(old swing ankle).
    np.testing.assert_allclose(new_pose.hip_m, pose.hip_m - pose.ankle_swing_m, atol=1e-12)
    np.testing.assert_allclose(new_pose.ankle_swing_m, -pose.ankle_swing_m, atol=1e-12)
    np.testing.assert_allclose(new_pose.knee_stance_m, pose.knee_swing_m - pose.ankle_swing_m, atol=1e-12)


def _angular_momentum(q: FloatArray, qd: FloatArray, params: BodyParameters, about: FloatArray) -> float:
    """Σ m (r − about) × v + Σ I ω of every body, pinned model (stance ankle at rest)."""
    p = params.as_array()
    positions = gen.body_com_positions(q, p) - about
    velocities = gen.body_com_jacobians(q, p) @ qd
    masses = [params.torso_mass_kg, params.thigh_mass_kg, params.shank_mass_kg]
    masses += [params.thigh_mass_kg, params.shank_mass_kg, params.hip_point_mass_kg]
    total = sum(
        m * (r[0] * v[1] - r[1] * v[0]) for m, r, v in zip(masses, positions, velocities, strict=True)
    )
    rates = ABSOLUTE_FROM_GENERALISED @ qd
    inertias = [params.torso_inertia_kgm2, params.thigh_inertia_kgm2, params.shank_inertia_kgm2]
    inertias += [params.thigh_inertia_kgm2, params.shank_inertia_kgm2]
    inertias += [params.pulley_a_inertia_kgm2, params.pulley_b_inertia_kgm2] * 2
    return float(total + np.dot(inertias, rates))


def _late_swing_state(seed: int) -> tuple[FloatArray, FloatArray]:
    rng = np.random.default_rng(seed)
    q = np.array([-0.05, -0.3, 0.1, 0.3, 0.1, 0, 0, 0, 0]) + rng.normal(0, 0.05, 9)
    qd = np.array([0.2, 1.5, -0.5, -1.0, -2.0, 1.0, 1.2, -1.0, -1.3]) + rng.normal(0, 0.3, 9)
    return q, qd


def test_impact_conserves_angular_momentum_about_the_landing_ankle() -> None:
    for seed in range(5):
        q, qd = _late_swing_state(seed)
        landing = forward_kinematics(q, PARAMS).ankle_swing_m
        new_q, new_qd = heel_strike_impact(q, qd, PARAMS)
        before = _angular_momentum(q, qd, PARAMS, landing)
        after = _angular_momentum(new_q, new_qd, PARAMS, np.zeros(2))
        assert abs(after - before) < 1e-9 * max(1.0, abs(before))
        assert abs(before) > 1.0


def test_impact_loses_kinetic_energy_and_keeps_pulley_absolute_rates() -> None:
    for seed in range(5):
        q, qd = _late_swing_state(seed)
        new_q, new_qd = heel_strike_impact(q, qd, PARAMS)
        assert kinetic_energy(new_q, new_qd, PARAMS) < kinetic_energy(q, qd, PARAMS)
        rates_before = ABSOLUTE_FROM_GENERALISED @ qd
        rates_after = ABSOLUTE_FROM_GENERALISED @ new_qd
        np.testing.assert_allclose(rates_after[[5, 6]], rates_before[[7, 8]], atol=1e-12)
        np.testing.assert_allclose(rates_after[[7, 8]], rates_before[[5, 6]], atol=1e-12)
        np.testing.assert_allclose(absolute_angles_rad(new_q)[0], absolute_angles_rad(q)[0])


def test_impact_of_a_foot_landing_at_rest_is_the_plain_swap() -> None:
    q, qd = _late_swing_state(7)
    jacobian = gen.swing_ankle_jacobian(q, PARAMS.as_array())
    qd_still_foot = qd - np.linalg.pinv(jacobian) @ (jacobian @ qd)
    np.testing.assert_allclose(swing_ankle_velocity(q, qd_still_foot, PARAMS), 0.0, atol=1e-12)
    impact = heel_strike_impact(q, qd_still_foot, PARAMS)
    swap = heel_strike_swap(q, qd_still_foot)
    np.testing.assert_allclose(impact[1], swap[1], atol=1e-9)
    # A moving foot is different: the impact must change the rates.
    assert not np.allclose(heel_strike_impact(q, qd, PARAMS)[1], heel_strike_swap(q, qd)[1])
