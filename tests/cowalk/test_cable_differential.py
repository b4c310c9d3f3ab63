"""Properties of the cable-differential maps (paper Eq. 4, 5, 18, 25)."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from cowalk.cable_differential import (
    PulleyRatios,
    belt_stretch_rad,
    joint_from_pulley,
    joint_torque_from_pulley_torque,
    pulley_from_joint,
    pulley_torque_from_joint_torque,
)
from cowalk.errors import ParameterError

ratios_st = st.builds(
    PulleyRatios,
    gamma_a=st.floats(0.05, 5.0),
    gamma_b=st.floats(0.05, 5.0),
)
angle_st = st.floats(-3.0, 3.0)
rate_st = st.floats(-20.0, 20.0)
torque_st = st.floats(-80.0, 80.0)


@given(ratios_st, angle_st, angle_st)
def test_eq4_inverts_eq18(ratios: PulleyRatios, hip: float, knee: float) -> None:
    a, b = pulley_from_joint(hip, knee, ratios)
    hip_back, knee_back = joint_from_pulley(a, b, ratios)
    assert hip_back == pytest.approx(hip, abs=1e-9)
    assert knee_back == pytest.approx(knee, abs=1e-9)


@given(ratios_st, angle_st, angle_st)
def test_eq18_inverts_eq4(ratios: PulleyRatios, a: float, b: float) -> None:
    hip, knee = joint_from_pulley(a, b, ratios)
    a_back, b_back = pulley_from_joint(hip, knee, ratios)
    assert a_back == pytest.approx(a, abs=1e-9)
    assert b_back == pytest.approx(b, abs=1e-9)


@given(ratios_st, rate_st, rate_st, torque_st, torque_st)
def test_virtual_work_holds_for_every_state(
    ratios: PulleyRatios, hip_rate: float, knee_rate: float, torque_a: float, torque_b: float
) -> None:
    rate_a, rate_b = pulley_from_joint(hip_rate, knee_rate, ratios)
    torque_h, torque_k = joint_torque_from_pulley_torque(torque_a, torque_b, ratios)
    pulley_power = torque_a * rate_a + torque_b * rate_b
    joint_power = torque_h * hip_rate + torque_k * knee_rate
    assert pulley_power == pytest.approx(joint_power, rel=1e-9, abs=1e-9)


@given(ratios_st, torque_st, torque_st)
def test_pulley_torques_for_joint_torques_reproduce_them(
    ratios: PulleyRatios, torque_h: float, torque_k: float
) -> None:
    torque_a, torque_b = pulley_torque_from_joint_torque(torque_h, torque_k, ratios)
    back_h, back_k = joint_torque_from_pulley_torque(torque_a, torque_b, ratios)
    assert back_h == pytest.approx(torque_h, abs=1e-9)
    assert back_k == pytest.approx(torque_k, abs=1e-9)


@given(ratios_st, angle_st, angle_st)
def test_belt_stretch_is_zero_for_consistent_states(ratios: PulleyRatios, hip: float, knee: float) -> None:
    a, b = pulley_from_joint(hip, knee, ratios)
    stretch_a, stretch_b = belt_stretch_rad(a, b, hip, knee, ratios)
    assert stretch_a == pytest.approx(0.0, abs=1e-12)
    assert stretch_b == pytest.approx(0.0, abs=1e-12)


def test_belt_stretch_measures_pulley_lead_over_the_joints() -> None:
    ratios = PulleyRatios()
    stretch_a, stretch_b = belt_stretch_rad(0.1, -0.2, 0.0, 0.0, ratios)
    assert (stretch_a, stretch_b) == pytest.approx((0.1, -0.2))


@given(ratios_st)
def test_matrices_match_the_functions(ratios: PulleyRatios) -> None:
    joint = np.array([0.3, -0.7])
    assert ratios.pulley_from_joint @ joint == pytest.approx(np.array(pulley_from_joint(*joint, ratios)))
    assert ratios.joint_from_pulley @ ratios.pulley_from_joint == pytest.approx(np.eye(2), abs=1e-12)
    assert ratios.joint_torque_from_pulley_torque @ ratios.pulley_torque_from_joint_torque == pytest.approx(
        np.eye(2), abs=1e-12
    )


def test_equal_pulleys_make_the_hip_the_mean_and_the_knee_half_the_difference() -> None:
    # Paper §II.B: with identical radii the hip moves at the mean pulley velocity, the knee at half
    # the difference.
    hip, knee = joint_from_pulley(2.0, 4.0, PulleyRatios(1.0, 1.0))
    assert (float(hip), float(knee)) == pytest.approx((3.0, 1.0))


def test_maps_broadcast_over_arrays() -> None:
    hip = np.linspace(-1, 1, 5)
    a, b = pulley_from_joint(hip, 0.5, PulleyRatios())
    assert a.shape == b.shape == (5,)


def test_built_device_knee_maximum_is_the_sum_of_ratios_times_the_pulley_limit() -> None:
    # Paper Table 1: 78.12 N·m at the knee with τ_a = −τ_b = τ_lim.
    _, knee = joint_torque_from_pulley_torque(-31.25, 31.25, PulleyRatios())
    assert float(knee) == pytest.approx(78.12, abs=0.01)


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf")])
def test_non_positive_or_non_finite_ratio_is_rejected(bad: float) -> None:
    with pytest.raises(ParameterError, match="gamma_a"):
        PulleyRatios(gamma_a=bad)
