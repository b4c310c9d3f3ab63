"""The gait report as JSON: profiles as lists on the phase grid, figures against the actuator limits."""

from __future__ import annotations

from typing import Any

from cowalk.actuator import (
    HIP_TORQUE_MAX_NM,
    KNEE_TORQUE_MAX_NM,
    PULLEY_SPEED_LIMIT_RAD_S,
    PULLEY_TORQUE_LIMIT_NM,
)
from cowalk.gait_analysis import PhaseProfile, TorqueSpeedProfile
from cowalk.gait_report import GaitReport, JointReport, PulleyReport

JOINT_TORQUE_MAX_NM = {"hip": HIP_TORQUE_MAX_NM, "knee": KNEE_TORQUE_MAX_NM}


def _profile(profile: PhaseProfile) -> dict[str, Any]:
    return {"mean": profile.mean.tolist(), "sd": profile.sd.tolist()}


def _torque_speed(profile: TorqueSpeedProfile) -> dict[str, Any]:
    return {
        "speed_mean_rad_s": profile.speed_mean_rad_s.tolist(),
        "torque_mean_nm": profile.torque_mean_nm.tolist(),
        "covariance": profile.covariance.tolist(),
        "peak_mean_torque_nm": profile.peak_mean_torque_nm,
        "peak_mean_speed_rad_s": profile.peak_mean_speed_rad_s,
    }


def _joint(name: str, joint: JointReport) -> dict[str, Any]:
    torque_max = JOINT_TORQUE_MAX_NM[name.rsplit("_", 1)[-1]]
    return {
        "desired_rad": _profile(joint.desired),
        "actual_rad": _profile(joint.actual),
        "total_error_rad": _profile(joint.total_error),
        "compliance_error_rad": _profile(joint.compliance_error),
        "torque_nm": _profile(joint.torque),
        "torque_speed": _torque_speed(joint.torque_speed),
        "rms_error_rad": joint.rms_error_rad,
        "rms_compliance_error_rad": joint.rms_compliance_error_rad,
        "peak_torque_nm": joint.peak_torque_nm,
        "peak_speed_rad_s": joint.peak_speed_rad_s,
        "torque_max_nm": torque_max,
        "peak_torque_fraction_of_max": joint.peak_torque_nm / torque_max,
    }


def _pulley(pulley: PulleyReport) -> dict[str, Any]:
    return {
        "torque_speed": _torque_speed(pulley.torque_speed),
        "peak_mean_torque_nm": pulley.peak_mean_torque_nm,
        "peak_torque_nm": pulley.peak_torque_nm,
        "peak_speed_rad_s": pulley.peak_speed_rad_s,
        "peak_torque_fraction_of_limit": pulley.peak_torque_nm / PULLEY_TORQUE_LIMIT_NM,
        "peak_speed_fraction_of_limit": pulley.peak_speed_rad_s / PULLEY_SPEED_LIMIT_RAD_S,
        "within_limits": pulley.peak_torque_nm <= PULLEY_TORQUE_LIMIT_NM
        and pulley.peak_speed_rad_s <= PULLEY_SPEED_LIMIT_RAD_S,
    }


def report_json(report: GaitReport) -> dict[str, Any]:
    """The report as a JSON-able dict (angles rad, torques N·m, speeds rad/s; phase 0-1, 101 points)."""
    phase = next(iter(report.joints.values())).desired.phase.tolist() if report.joints else []
    return {
        "phase": phase,
        "strides": dict(report.strides),
        "limits": {
            "pulley_torque_limit_nm": PULLEY_TORQUE_LIMIT_NM,
            "pulley_speed_limit_rad_s": PULLEY_SPEED_LIMIT_RAD_S,
            "hip_torque_max_nm": HIP_TORQUE_MAX_NM,
            "knee_torque_max_nm": KNEE_TORQUE_MAX_NM,
        },
        "joints": {name: _joint(name, joint) for name, joint in report.joints.items()},
        "pulleys": {name: _pulley(pulley) for name, pulley in report.pulleys.items()},
    }
