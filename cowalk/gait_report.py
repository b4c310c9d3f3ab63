"""The gait-cycle report of a session (paper Figs. 9-10) from 1 kHz telemetry columns.

For each leg, strides run between its successive heel strikes. Per joint: desired and actual angle,
total error (actual − desired), the error due to belt compliance (actual − the angle the pulley angles
imply with rigid belts, paper §IV), joint torque, torque-speed; per pulley: torque-speed. All as mean ± sd
on a 0-100 % gait-phase grid, plus RMS and peak figures over the analysed strides.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from cowalk.cable_differential import PulleyRatios, joint_from_pulley
from cowalk.errors import ParameterError
from cowalk.gait_analysis import (
    PhaseProfile,
    TorqueSpeedProfile,
    profile_from_strides,
    rms,
    stride_matrix,
    torque_speed_profile_from_strides,
)

FloatArray = npt.NDArray[np.float64]

LEG_NAMES = ("left", "right")
JOINT_NAMES = ("hip", "knee")
PULLEY_NAMES = ("a", "b")
JOINT_SIGNAL_KINDS = ("desired", "actual", "total_error", "compliance_error", "torque", "speed")
"""The per-joint signals a report is made of, as stride matrices (``joint_report_from_strides``)."""


@dataclass(frozen=True)
class JointReport:
    """One joint over the analysed strides (angles in rad, torques in N·m, speeds in rad/s)."""

    desired: PhaseProfile
    actual: PhaseProfile
    total_error: PhaseProfile
    compliance_error: PhaseProfile
    torque: PhaseProfile
    torque_speed: TorqueSpeedProfile
    rms_error_rad: float
    rms_compliance_error_rad: float
    peak_torque_nm: float
    peak_speed_rad_s: float


@dataclass(frozen=True)
class PulleyReport:
    """One driving pulley over the analysed strides."""

    torque_speed: TorqueSpeedProfile
    peak_torque_nm: float
    peak_speed_rad_s: float

    @property
    def peak_mean_torque_nm(self) -> float:
        """Largest |mean torque| over the cycle (the paper's "maximum averaged torque", 8.09 N·m)."""
        return self.torque_speed.peak_mean_torque_nm


def joint_report_from_strides(
    strides: Mapping[str, FloatArray],
    rms_error_rad: float,
    rms_compliance_error_rad: float,
    peak_torque_nm: float,
    peak_speed_rad_s: float,
) -> JointReport:
    """A joint's report from its (strides, phase points) matrices and its window figures.

    Args:
        strides: matrices keyed ``desired``, ``actual``, ``total_error``, ``compliance_error``, ``torque``,
            ``speed``.
        rms_error_rad, rms_compliance_error_rad: RMS over the analysed samples in rad.
        peak_torque_nm, peak_speed_rad_s: peaks over the analysed samples.
    """
    return JointReport(
        desired=profile_from_strides(strides["desired"]),
        actual=profile_from_strides(strides["actual"]),
        total_error=profile_from_strides(strides["total_error"]),
        compliance_error=profile_from_strides(strides["compliance_error"]),
        torque=profile_from_strides(strides["torque"]),
        torque_speed=torque_speed_profile_from_strides(strides["speed"], strides["torque"]),
        rms_error_rad=rms_error_rad,
        rms_compliance_error_rad=rms_compliance_error_rad,
        peak_torque_nm=peak_torque_nm,
        peak_speed_rad_s=peak_speed_rad_s,
    )


@dataclass(frozen=True)
class GaitReport:
    """Everything of Figs. 9-10 for both legs.

    Attributes:
        strides: complete strides analysed per leg (``left``, ``right``).
        joints: keyed ``left_hip``, ``left_knee``, ``right_hip``, ``right_knee``.
        pulleys: keyed ``left_a``, ``left_b``, ``right_a``, ``right_b``.
    """

    strides: dict[str, int]
    joints: dict[str, JointReport]
    pulleys: dict[str, PulleyReport]


def _window(time_s: FloatArray, strikes: FloatArray) -> npt.NDArray[np.bool_]:
    inside: npt.NDArray[np.bool_] = (time_s >= strikes[0]) & (time_s <= strikes[-1])
    return inside


def _joint_report(
    columns: Mapping[str, FloatArray], leg: str, joint: str, implied: FloatArray, strikes: FloatArray
) -> JointReport:
    time_s = columns["time_s"]
    actual = columns[f"{leg}_{joint}_angle_rad"]
    desired = columns[f"{leg}_{joint}_desired_rad"]
    torque = columns[f"{leg}_{joint}_torque_nm"]
    speed = columns[f"{leg}_{joint}_velocity_rad_s"]
    signals = {
        "desired": desired,
        "actual": actual,
        "total_error": actual - desired,
        "compliance_error": actual - implied,
        "torque": torque,
        "speed": speed,
    }
    window = _window(time_s, strikes)
    return joint_report_from_strides(
        {name: stride_matrix(time_s, signal, strikes) for name, signal in signals.items()},
        rms_error_rad=rms(signals["total_error"][window]),
        rms_compliance_error_rad=rms(signals["compliance_error"][window]),
        peak_torque_nm=float(np.max(np.abs(torque[window]))),
        peak_speed_rad_s=float(np.max(np.abs(speed[window]))),
    )


def _pulley_report(
    columns: Mapping[str, FloatArray], leg: str, pulley: str, strikes: FloatArray
) -> PulleyReport:
    time_s = columns["time_s"]
    torque = columns[f"{leg}_pulley_{pulley}_torque_nm"]
    speed = columns[f"{leg}_pulley_{pulley}_velocity_rad_s"]
    profile = torque_speed_profile_from_strides(
        stride_matrix(time_s, speed, strikes), stride_matrix(time_s, torque, strikes)
    )
    window = _window(time_s, strikes)
    return PulleyReport(
        torque_speed=profile,
        peak_torque_nm=float(np.max(np.abs(torque[window]))),
        peak_speed_rad_s=float(np.max(np.abs(speed[window]))),
    )


def gait_report(
    columns: Mapping[str, FloatArray],
    heel_strikes_s: Mapping[str, FloatArray],
    ratios: PulleyRatios | None = None,
) -> GaitReport:
    """Build the report from telemetry columns and each leg's heel strikes.

    Args:
        columns: telemetry by name (``cowalk.device.COLUMNS`` naming), 1-D arrays.
        heel_strikes_s: per leg (``left``, ``right``), the heel strikes bounding the strides to analyse.
        ratios: the device's pulley ratios, for the rigid-belt joint angles.

    Returns:
        The report.

    Raises:
        ParameterError: a leg has fewer than two heel strikes, or a column is missing.
    """
    ratios = ratios or PulleyRatios()
    joints: dict[str, JointReport] = {}
    pulleys: dict[str, PulleyReport] = {}
    strides: dict[str, int] = {}
    for leg in LEG_NAMES:
        strikes = np.asarray(heel_strikes_s.get(leg, np.empty(0)), dtype=np.float64)
        if strikes.size < 2:
            raise ParameterError(
                f"{leg} leg: need at least two heel strikes for a stride, got {strikes.size}"
            )
        try:
            implied_hip, implied_knee = joint_from_pulley(
                columns[f"{leg}_pulley_a_angle_rad"], columns[f"{leg}_pulley_b_angle_rad"], ratios
            )
            for joint, implied in (("hip", implied_hip), ("knee", implied_knee)):
                joints[f"{leg}_{joint}"] = _joint_report(columns, leg, joint, implied, strikes)
            for pulley in PULLEY_NAMES:
                pulleys[f"{leg}_{pulley}"] = _pulley_report(columns, leg, pulley, strikes)
        except KeyError as exc:
            raise ParameterError(f"telemetry lacks column {exc.args[0]!r}") from None
        strides[leg] = int(strikes.size - 1)
    return GaitReport(strides=strides, joints=joints, pulleys=pulleys)
