"""Settings the DSP accepts (the record the simulator takes); their hard bounds are in ``cowalk.device``."""

from __future__ import annotations

import math
from dataclasses import dataclass

from cowalk.device import SettingRangeError, check_assistance, check_gait_period
from cowalk.gait_reference import EXPERIMENT_AMPLITUDE_SCALE, EXPERIMENT_GAIT_PERIOD_S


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
