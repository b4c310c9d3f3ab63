"""The design spec of paper §II.A."""

import pytest

from cowalk.design_spec import design_load, design_spec, stride_maxima
from cowalk.errors import ParameterError


def test_stride_maxima_are_the_papers() -> None:
    maxima = stride_maxima()
    assert maxima.hip_moment_max_nm == pytest.approx(54.4)
    assert maxima.knee_moment_max_nm == pytest.approx(37.8)
    assert maxima.hip_speed_max_rad_s == pytest.approx(3.49)
    assert maxima.knee_speed_max_rad_s == pytest.approx(7.37)


def test_default_spec_is_100_kg_at_60_percent() -> None:
    spec = design_spec()
    assert spec.hip_spec_nm == pytest.approx(57.57, abs=0.005)
    assert spec.knee_spec_nm == pytest.approx(40.0, abs=0.005)


def test_spec_is_linear_in_mass_and_assistance() -> None:
    assert design_spec(50.0, 0.3).hip_spec_nm == pytest.approx(design_spec().hip_spec_nm / 4)


def test_design_load_peaks_at_the_spec() -> None:
    load = design_load()
    assert abs(load.hip_torque_nm).max() == pytest.approx(design_spec().hip_spec_nm)
    assert abs(load.knee_speed_rad_s).max() == pytest.approx(7.37)


@pytest.mark.parametrize(("mass", "assist"), [(0.0, 0.6), (100.0, 0.0), (100.0, 1.5), (-5.0, 0.5)])
def test_out_of_range_mass_or_assistance_is_refused(mass: float, assist: float) -> None:
    with pytest.raises(ParameterError):
        design_spec(mass, assist)
