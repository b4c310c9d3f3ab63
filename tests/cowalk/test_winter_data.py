"""The packaged Winter stride table."""

from importlib import resources

import numpy as np
import pytest

from cowalk.errors import DataError
from cowalk.winter_data import STRIDE_FILE, parse_stride_csv, winter_stride


def _packaged_text() -> str:
    return resources.files("cowalk").joinpath("data", "winter", STRIDE_FILE).read_text("utf-8")


def test_stride_holds_frames_28_to_97_heel_strike_to_heel_strike() -> None:
    stride = winter_stride()
    assert stride.frame[0] == 28
    assert stride.frame[-1] == 97
    assert stride.frame.size == 70
    assert stride.period_s == pytest.approx(0.987, abs=1e-3)
    assert stride.toe_off_phase == pytest.approx(42 / 69)


def test_stride_keeps_the_book_values_in_radians() -> None:
    stride = winter_stride()
    # Frame 28 (HCR): hip moment −54.4 N·m is the stride's largest (the paper's 54.4).
    assert stride.hip_moment_nm[0] == pytest.approx(-54.4)
    assert np.rad2deg(stride.hip_angle_rad).max() < 40.0
    assert np.rad2deg(stride.knee_angle_rad).max() > 55.0


def test_provenance_readme_is_packaged_with_the_data() -> None:
    readme = resources.files("cowalk").joinpath("data", "winter", "README.md").read_text("utf-8")
    assert "Winter" in readme
    assert "frames 28" in readme


def test_truncated_table_is_refused_with_the_missing_frames_named() -> None:
    lines = _packaged_text().splitlines()
    truncated = "\n".join(lines[:60])
    with pytest.raises(DataError, match="frames 28-97"):
        parse_stride_csv(truncated)


def test_non_numeric_value_is_refused_with_its_line() -> None:
    lines = _packaged_text().splitlines()
    lines[30] = lines[30].replace(",", ",x", 1)
    with pytest.raises(DataError, match="line 31"):
        parse_stride_csv("\n".join(lines))


def test_missing_column_is_refused_with_its_name() -> None:
    text = _packaged_text().replace("knee_moment_Nm", "knee_torque")
    with pytest.raises(DataError, match="knee_moment_Nm"):
        parse_stride_csv(text)
