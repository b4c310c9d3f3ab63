"""Gait-cycle analysis: strides from heel strikes, mean ± sd on a gait-phase grid (paper Figs. 9-10).

Every stride runs from one heel strike of a leg to its next. Signals are resampled onto a uniform grid
of gait phase 0-100 % (linear interpolation in time), stacked stride by stride, and averaged. Torque-speed
pairs also get their 2×2 covariance per phase point, drawn as the sd ellipses of Fig. 10.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from cowalk.errors import ParameterError

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

PHASE_GRID_POINTS = 101
"""Points of the gait-phase grid, 0 %, 1 %, ... 100 %."""


def phase_grid(n_points: int = PHASE_GRID_POINTS) -> FloatArray:
    """Uniform gait phase from 0 to 1 inclusive."""
    return np.linspace(0.0, 1.0, n_points)


def heel_strike_indices(stance: BoolArray) -> npt.NDArray[np.intp]:
    """Sample indices where a leg's stance flag rises (swing → stance).

    Args:
        stance: one leg's stance flag per sample.

    Returns:
        Indices ``i`` with ``stance[i-1]`` false and ``stance[i]`` true.
    """
    flags = np.asarray(stance, dtype=bool)
    return np.flatnonzero(~flags[:-1] & flags[1:]) + 1


def stride_matrix(
    time_s: FloatArray,
    signal: FloatArray,
    heel_strike_times_s: FloatArray,
    n_points: int = PHASE_GRID_POINTS,
) -> FloatArray:
    """A signal resampled stride by stride onto the gait-phase grid.

    Args:
        time_s: sample times in s, increasing.
        signal: the signal at those times.
        heel_strike_times_s: successive heel strikes of one leg in s; k + 1 of them bound k strides.
        n_points: grid points per stride.

    Returns:
        Shape (strides, n_points); empty (0, n_points) with fewer than two heel strikes.

    Raises:
        ParameterError: shapes differ, time does not increase, or heel strikes are out of the record.
    """
    time_s = np.asarray(time_s, dtype=np.float64)
    signal = np.asarray(signal, dtype=np.float64)
    strikes = np.asarray(heel_strike_times_s, dtype=np.float64)
    if time_s.shape != signal.shape or time_s.ndim != 1:
        raise ParameterError(f"time and signal must be equal 1-D arrays: {time_s.shape} vs {signal.shape}")
    if strikes.size < 2:
        return np.empty((0, n_points))
    if np.any(np.diff(time_s) <= 0.0) or np.any(np.diff(strikes) <= 0.0):
        raise ParameterError("sample times and heel strikes must increase strictly")
    if strikes[0] < time_s[0] or strikes[-1] > time_s[-1]:
        raise ParameterError(
            f"heel strikes {strikes[0]:.3f}-{strikes[-1]:.3f} s lie outside the record "
            f"{time_s[0]:.3f}-{time_s[-1]:.3f} s"
        )
    grid = phase_grid(n_points)
    starts, ends = strikes[:-1], strikes[1:]
    sample_times = starts[:, None] + grid[None, :] * (ends - starts)[:, None]
    resampled: FloatArray = np.interp(sample_times.ravel(), time_s, signal).reshape(sample_times.shape)
    return resampled


@dataclass(frozen=True)
class PhaseProfile:
    """Mean ± sd of a signal over strides on the gait-phase grid.

    Attributes:
        phase: grid, 0-1.
        mean: mean over strides at each phase.
        sd: sample standard deviation over strides (0 with one stride).
        n_strides: strides averaged.
    """

    phase: FloatArray
    mean: FloatArray
    sd: FloatArray
    n_strides: int


def profile_from_strides(strides: FloatArray) -> PhaseProfile:
    """Mean ± sd of a (strides, n_points) matrix.

    Raises:
        ParameterError: no strides.
    """
    if strides.ndim != 2 or strides.shape[0] == 0:
        raise ParameterError(f"need at least one stride, got an array of shape {strides.shape}")
    n = strides.shape[0]
    sd = strides.std(axis=0, ddof=1) if n > 1 else np.zeros(strides.shape[1])
    return PhaseProfile(phase=phase_grid(strides.shape[1]), mean=strides.mean(axis=0), sd=sd, n_strides=n)


def phase_profile(
    time_s: FloatArray,
    signal: FloatArray,
    heel_strike_times_s: FloatArray,
    n_points: int = PHASE_GRID_POINTS,
) -> PhaseProfile:
    """Mean ± sd of a signal over the strides the heel strikes bound (paper Fig. 9).

    Args:
        time_s: sample times in s.
        signal: the signal.
        heel_strike_times_s: successive heel strikes of one leg in s.
        n_points: grid points.

    Returns:
        The profile.
    """
    return profile_from_strides(stride_matrix(time_s, signal, heel_strike_times_s, n_points))


@dataclass(frozen=True)
class TorqueSpeedProfile:
    """Mean torque-speed trajectory over strides with its covariance (paper Fig. 10).

    Attributes:
        phase: grid, 0-1.
        speed_mean_rad_s, torque_mean_nm: mean trajectory.
        covariance: (n_points, 2, 2) covariance of (speed, torque) over strides at each phase.
        n_strides: strides averaged.
    """

    phase: FloatArray
    speed_mean_rad_s: FloatArray
    torque_mean_nm: FloatArray
    covariance: FloatArray
    n_strides: int

    @property
    def peak_mean_torque_nm(self) -> float:
        """Largest |mean torque| over the cycle (the paper's "maximum averaged torque")."""
        return float(np.max(np.abs(self.torque_mean_nm)))

    @property
    def peak_mean_speed_rad_s(self) -> float:
        """Largest |mean speed| over the cycle."""
        return float(np.max(np.abs(self.speed_mean_rad_s)))


def torque_speed_profile_from_strides(speed: FloatArray, torque: FloatArray) -> TorqueSpeedProfile:
    """Mean and covariance of stride matrices of speed and torque, both (strides, n_points).

    Raises:
        ParameterError: mismatched shapes or no strides.
    """
    if speed.shape != torque.shape or speed.ndim != 2 or speed.shape[0] == 0:
        raise ParameterError(
            f"speed and torque need equal (strides, points) shapes: {speed.shape}, {torque.shape}"
        )
    n = speed.shape[0]
    centred = np.stack([speed - speed.mean(axis=0), torque - torque.mean(axis=0)], axis=-1)
    covariance = np.einsum("spi,spj->pij", centred, centred) / max(n - 1, 1)
    return TorqueSpeedProfile(
        phase=phase_grid(speed.shape[1]),
        speed_mean_rad_s=speed.mean(axis=0),
        torque_mean_nm=torque.mean(axis=0),
        covariance=covariance,
        n_strides=n,
    )


def sd_ellipse(mean: FloatArray, covariance: FloatArray, n_points: int = 48) -> FloatArray:
    """The one-sd ellipse of a 2-D normal as a closed polyline.

    Args:
        mean: centre, shape (2,).
        covariance: 2×2 symmetric positive semi-definite matrix.
        n_points: vertices.

    Returns:
        Shape (n_points, 2): points ``mean + L·[cos θ, sin θ]`` with ``L Lᵀ = covariance``.
    """
    values, vectors = np.linalg.eigh(np.asarray(covariance, dtype=np.float64))
    axes = vectors * np.sqrt(np.clip(values, 0.0, None))
    theta = np.linspace(0.0, 2.0 * np.pi, n_points)
    circle = np.stack([np.cos(theta), np.sin(theta)])
    points: FloatArray = (np.asarray(mean, dtype=np.float64)[:, None] + axes @ circle).T
    return points


def rms(values: FloatArray) -> float:
    """Root mean square of an array (0 for an empty one)."""
    values = np.asarray(values, dtype=np.float64)
    return float(np.sqrt(np.mean(values**2))) if values.size else 0.0
