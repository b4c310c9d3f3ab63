"""The device's facts that every layer shares: the 1 kHz sample's columns and the settings' hard bounds.

The bridge decodes into these columns, the server checks settings against these bounds, and the simulated
orthosis produces both; none of them owns them. Physical legs are ``left`` and ``right``; the model's
stance/swing labelling never leaves the simulator. Angles are flexion positive (paper convention), torques
are the ones acting on the joint or pulley.
"""

from __future__ import annotations

import math

from cowalk.errors import ParameterError

LEGS = ("right", "left")
"""Physical legs in index order: 0 = right, 1 = left."""
RIGHT = 0
LEFT = 1

GLOBAL_COLUMNS = (
    "time_s",
    "gait_phase",
    "gait_period_s",
    "amplitude_scale",
    "torso_angle_rad",
    "torso_rate_rad_s",
)
"""Columns of the whole device. ``gait_period_s`` is the period the DSP applies at that tick: while a new
period ramps in it is the instantaneous value (1 / phase rate), not the requested target."""
LEG_COLUMNS = (
    "hip_angle_rad",
    "knee_angle_rad",
    "hip_velocity_rad_s",
    "knee_velocity_rad_s",
    "hip_desired_rad",
    "knee_desired_rad",
    "hip_torque_nm",
    "knee_torque_nm",
    "pulley_a_angle_rad",
    "pulley_b_angle_rad",
    "pulley_a_velocity_rad_s",
    "pulley_b_velocity_rad_s",
    "pulley_a_torque_nm",
    "pulley_b_torque_nm",
    "heel_pressure_n",
    "metatarsal_pressure_n",
    "stance",
    "assistance",
    "wearer_hip_torque_nm",
    "wearer_knee_torque_nm",
)
"""Per-leg columns. ``*_desired_rad`` is the reference at the applied amplitude (what full assistance
tracks); ``hip/knee_torque_nm`` is what the joint torque sensors read (the belts' torque on the joint);
``pulley_*_torque_nm`` the actuator torque (from q-axis current); ``wearer_*`` is simulation truth that no
real sensor gives."""

COLUMNS: tuple[str, ...] = GLOBAL_COLUMNS + tuple(f"{leg}_{c}" for leg in LEGS for c in LEG_COLUMNS)
COLUMN_INDEX = {name: i for i, name in enumerate(COLUMNS)}
N_GLOBAL = len(GLOBAL_COLUMNS)
N_LEG = len(LEG_COLUMNS)


def leg_column(leg: int, name: str) -> int:
    """Index of a per-leg column for physical leg ``leg`` (0 right, 1 left)."""
    return N_GLOBAL + leg * N_LEG + LEG_COLUMNS.index(name)


# -- the settings' hard bounds ----------------------------------------------------------------------

ASSISTANCE_MIN = 0.0
ASSISTANCE_MAX = 1.0
GAIT_PERIOD_MIN_S = 0.9
"""Shortest gait period the device walks (fast walking)."""
GAIT_PERIOD_MAX_S = 4.0
"""Longest gait period the device walks (very slow gait training)."""


class SettingRangeError(ParameterError):
    """A setting outside the device's hard bounds; keeps the bound it broke.

    Attributes:
        setting: the setting's name.
        value: the refused value.
        low, high: the allowed range.
    """

    def __init__(self, setting: str, value: float, low: float, high: float) -> None:
        super().__init__(f"{setting} must be within [{low:g}, {high:g}], got {value!r}")
        self.setting = setting
        self.value = value
        self.low = low
        self.high = high


def check_assistance(value: float, setting: str = "assistance") -> float:
    """The assistance fraction if it is within [0, 1]; raises ``SettingRangeError`` otherwise."""
    if not math.isfinite(value) or not ASSISTANCE_MIN <= value <= ASSISTANCE_MAX:
        raise SettingRangeError(setting, value, ASSISTANCE_MIN, ASSISTANCE_MAX)
    return float(value)


def check_gait_period(value: float) -> float:
    """The gait period in s if within the device's bounds; raises ``SettingRangeError`` otherwise."""
    if not math.isfinite(value) or not GAIT_PERIOD_MIN_S <= value <= GAIT_PERIOD_MAX_S:
        raise SettingRangeError("gait_period_s", value, GAIT_PERIOD_MIN_S, GAIT_PERIOD_MAX_S)
    return float(value)
