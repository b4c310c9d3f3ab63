"""Gait-cycle analysis on signals whose answer is known."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from cowalk.errors import ParameterError
from cowalk.gait_analysis import (
    heel_strike_indices,
    phase_profile,
    profile_from_strides,
    sd_ellipse,
    stride_matrix,
    torque_speed_profile_from_strides,
)


def _uneven_strides(periods: list[float], dt: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    strikes = np.concatenate([[0.0], np.cumsum(periods)])
    time = np.arange(0.0, strikes[-1] + dt / 2, dt)
    return time, strikes


def test_heel_strikes_are_the_rising_edges_of_stance() -> None:
    stance = np.array([1, 1, 0, 0, 1, 1, 1, 0, 1], dtype=bool)
    assert heel_strike_indices(stance).tolist() == [4, 8]


def test_a_periodic_signal_averages_to_itself_whatever_the_stride_length() -> None:
    periods = [1.0, 1.3, 0.9, 1.1]
    time, strikes = _uneven_strides(periods)
    phase = np.interp(time, strikes, np.arange(strikes.size))  # cycles since the first strike
    signal = np.sin(2 * np.pi * phase) + 0.2 * np.cos(4 * np.pi * phase)
    profile = phase_profile(time, signal, strikes)
    grid = profile.phase
    assert profile.n_strides == 4
    assert profile.mean == pytest.approx(np.sin(2 * np.pi * grid) + 0.2 * np.cos(4 * np.pi * grid), abs=1e-4)
    assert profile.sd.max() < 1e-3


def test_sd_is_the_stride_to_stride_spread() -> None:
    time, strikes = _uneven_strides([1.0] * 3)
    offsets = np.array([0.0, 1.0, 2.0])
    signal = np.interp(time, [0, 1, 1.0001, 2, 2.0001, 3], [0, 0, 1, 1, 2, 2])
    matrix = stride_matrix(time, signal, strikes, 11)
    inner = matrix[:, 1:-1]
    assert inner.mean(axis=1) == pytest.approx(offsets, abs=1e-3)
    profile = profile_from_strides(inner)
    assert profile.sd == pytest.approx(np.ones(9), abs=1e-3)  # sd of 0, 1, 2


def test_fewer_than_two_heel_strikes_give_no_strides() -> None:
    time = np.linspace(0, 1, 11)
    assert stride_matrix(time, time, np.array([0.5])).shape == (0, 101)
    with pytest.raises(ParameterError, match="at least one stride"):
        phase_profile(time, time, np.array([0.5]))


def test_heel_strikes_outside_the_record_are_refused() -> None:
    time = np.linspace(0, 1, 11)
    with pytest.raises(ParameterError, match="outside the record"):
        stride_matrix(time, time, np.array([0.2, 1.5]))


@given(st.floats(-5, 5), st.floats(-5, 5), st.floats(0.1, 3), st.floats(0.1, 3), st.floats(-0.9, 0.9))
def test_sd_ellipse_has_the_covariance_it_was_drawn_from(
    mx: float, my: float, sx: float, sy: float, rho: float
) -> None:
    cov = np.array([[sx**2, rho * sx * sy], [rho * sx * sy, sy**2]])
    points = sd_ellipse(np.array([mx, my]), cov, 400)[:-1]
    centred = points - np.array([mx, my])
    # Points spread uniformly in angle on a one-sd ellipse have covariance Σ / 2.
    assert 2 * np.cov(centred.T, bias=True) == pytest.approx(cov, rel=1e-6, abs=1e-9)


def test_torque_speed_covariance_matches_numpy() -> None:
    rng = np.random.default_rng(1)
    speed = rng.normal(size=(30, 5))
    torque = 0.5 * speed + rng.normal(size=(30, 5))
    profile = torque_speed_profile_from_strides(speed, torque)
    for p in range(5):
        assert profile.covariance[p] == pytest.approx(np.cov(speed[:, p], torque[:, p]))
    assert profile.peak_mean_torque_nm == pytest.approx(np.abs(torque.mean(axis=0)).max())
