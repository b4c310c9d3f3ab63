"""Anthropometrics (Winter Table 4.1) and the combination of device and wearer into rigid bodies."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from cowalk.dynamics import _generated as gen
from cowalk.dynamics.anthropometrics import (
    HAT,
    SHANK_AND_FOOT,
    THIGH,
    WearerParameters,
    wearer_segments,
)
from cowalk.dynamics.kinematics import body_com_positions
from cowalk.dynamics.parameters import (
    BodyParameters,
    DeviceParameters,
    combine_body_parameters,
    default_body_parameters,
)
from cowalk.errors import ParameterError

DEVICE_TOTAL_MASS_KG = 6.03 + 2 * (0.942 + 0.49) + 2 * (0.243 + 0.241)


def test_winter_rows_add_up_to_the_whole_body() -> None:
    assert HAT.mass_fraction + 2 * (THIGH.mass_fraction + SHANK_AND_FOOT.mass_fraction) == (
        pytest.approx(1.0)
    )


def test_the_experiment_subject_has_winter_segment_masses_and_lengths() -> None:
    segments = wearer_segments(WearerParameters())
    assert segments.hat.mass_kg == pytest.approx(0.678 * 62.0)
    assert segments.thigh.mass_kg == pytest.approx(6.2)
    assert segments.shank.mass_kg == pytest.approx(0.061 * 62.0)
    assert segments.thigh.length_m == pytest.approx(0.245 * 1.70)
    assert segments.shank.com_distance_m == pytest.approx(0.606 * 0.246 * 1.70)
    assert segments.thigh.inertia_kgm2 == pytest.approx(6.2 * (0.323 * 0.245 * 1.70) ** 2)


def test_combined_bodies_carry_device_plus_wearer_mass() -> None:
    assert default_body_parameters().total_mass_kg == pytest.approx(62.0 + DEVICE_TOTAL_MASS_KG)


def test_device_alone_reproduces_table_2() -> None:
    params = combine_body_parameters(include_wearer=False)
    assert params.total_mass_kg == pytest.approx(DEVICE_TOTAL_MASS_KG)
    assert params.torso_com_angle_rad == 0.506
    assert params.thigh_inertia_kgm2 == 0.0246
    assert params.shank_com_distance_m == 0.125
    assert params.pulley_a_inertia_kgm2 == 0.0147


def test_combined_inertias_obey_the_parallel_axis_theorem_about_the_joint() -> None:
    device = DeviceParameters()
    params = default_body_parameters()
    shank = wearer_segments(WearerParameters()).shank
    about_knee = params.shank_inertia_kgm2 + params.shank_mass_kg * params.shank_com_distance_m**2
    expected = (
        device.shank_inertia_kgm2
        + device.shank_mass_kg * device.shank_com_distance_m**2
        + shank.inertia_kgm2
        + shank.mass_kg * shank.com_distance_m**2
    )
    assert about_knee == pytest.approx(expected)


def test_torso_com_is_the_mass_weighted_mean_of_device_torso_and_hat() -> None:
    params = default_body_parameters()
    device = DeviceParameters()
    hat = wearer_segments(WearerParameters()).hat
    q = np.zeros(9)
    coms = body_com_positions(q, params)
    hip = coms[gen.BODY_NAMES.index("hip_point")]
    torso = coms[gen.BODY_NAMES.index("torso")] - hip
    # Upright: the device torso COM is behind (x < 0) and above the hip (α_u towards the back).
    device_com = device.torso_com_distance_m * np.array(
        [-math.sin(device.torso_com_angle_rad), math.cos(device.torso_com_angle_rad)]
    )
    expected = device.torso_mass_kg * device_com + hat.mass_kg * np.array([0, hat.com_distance_m])
    np.testing.assert_allclose(torso, expected / params.torso_mass_kg, atol=1e-12)
    assert torso[0] < 0.0


def test_adding_rotor_inertia_raises_both_pulleys() -> None:
    params = combine_body_parameters(DeviceParameters(added_rotor_inertia_kgm2=0.002))
    assert params.pulley_a_inertia_kgm2 == pytest.approx(0.0167)
    assert params.pulley_b_inertia_kgm2 == pytest.approx(0.0167)


def test_the_flat_array_follows_the_generated_parameter_names() -> None:
    params = default_body_parameters()
    assert tuple(f.name for f in dataclasses.fields(BodyParameters)) == gen.PARAM_NAMES
    array = params.as_array()
    assert array.shape == (gen.NUM_PARAMS,)
    assert array[gen.PARAM_NAMES.index("belt_b_stiffness_nm_per_rad")] == 46.8


def test_without_friction_zeroes_every_friction_coefficient_only() -> None:
    params = default_body_parameters()
    frictionless = params.without_friction()
    assert frictionless.pulley_a_coulomb_nm == 0.0
    assert frictionless.pulley_b_viscous_nms_per_rad == 0.0
    assert frictionless.torso_mass_kg == params.torso_mass_kg
    assert params.pulley_a_coulomb_nm > 0.0


@pytest.mark.parametrize(("mass_kg", "height_m"), [(5.0, 1.7), (62.0, 3.0), (math.nan, 1.7)])
def test_implausible_wearers_are_rejected(mass_kg: float, height_m: float) -> None:
    with pytest.raises(ParameterError, match="must be in"):
        WearerParameters(mass_kg=mass_kg, height_m=height_m)


def test_negative_device_values_are_rejected() -> None:
    with pytest.raises(ParameterError, match="thigh_mass_kg"):
        DeviceParameters(thigh_mass_kg=-1.0)
    with pytest.raises(ParameterError, match="shank_length_m"):
        DeviceParameters(shank_length_m=0.0)
