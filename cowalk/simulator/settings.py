"""Settings the DSP accepts, their hard bounds, and the rates at which it applies them."""

from __future__ import annotations

import math
from dataclasses import dataclass

from cowalk.errors import ParameterError
from cowalk.gait_reference import EXPERIMENT_AMPLITUDE_SCALE, EXPERIMENT_GAIT_PERIOD_S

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


@dataclass(frozen=True)
class DeviceSettings:
    """What the therapist sets: assistance per leg, gait period, and whether the device walks.

    Attributes:
        assistance_right, assistance_left: 0 (transparent) to 1 (full trajectory tracking).
        gait_period_s: heel strike to heel strike of one leg, in s.
        amplitude_scale: the reference's amplitude (the experiment's 4/5).
        walking: False brings the legs smoothly to standing.
    """

    assistance_right: float = 1.0
    assistance_left: float = 1.0
    gait_period_s: float = EXPERIMENT_GAIT_PERIOD_S
    amplitude_scale: float = EXPERIMENT_AMPLITUDE_SCALE
    walking: bool = True

    def __post_init__(self) -> None:
        check_assistance(self.assistance_right, "assistance_right")
        check_assistance(self.assistance_left, "assistance_left")
        check_gait_period(self.gait_period_s)
        if not math.isfinite(self.amplitude_scale) or not 0.0 <= self.amplitude_scale <= 1.0:
            raise SettingRangeError("amplitude_scale", self.amplitude_scale, 0.0, 1.0)
