"""The simulated wearer: body, how much of the needed joint torque each leg produces, and variability."""

from __future__ import annotations

import math
from dataclasses import dataclass

from cowalk.dynamics.anthropometrics import EXPERIMENT_SUBJECT_HEIGHT_M, EXPERIMENT_SUBJECT_MASS_KG
from cowalk.errors import ParameterError


@dataclass(frozen=True)
class WearerProfile:
    """A person in the orthosis.

    The torque a leg *needs* is the plant's inverse dynamics toward the wearer's intended motion: the
    device's reference with this stride's amplitude factor, with feedback (``gait_stiffness_per_s2``,
    ``gait_damping_per_s``) on the error. Each leg produces ``torque_share`` of that in swing: 1 is a
    healthy leg, lower a paretic one, 0 a passive leg as in the paper's experiment. Nobody walks without
    carrying their own weight, so a stance leg produces at least ``passive_stance_support`` of its
    needed torque (``support + (1 − support)·share``), and the trunk is always held upright through the
    stance foot and ankle. What the wearer does not produce, the device's belts must carry: that is
    where the paper's stance-phase compliance error comes from. Variability: each stride's amplitude is
    drawn around 1, and a correlated (Ornstein-Uhlenbeck) torque noise acts at every joint.

    Attributes:
        mass_kg: body mass in kg.
        height_m: body height in m.
        torque_share_right, torque_share_left: share of the needed swing torque, 0-1.
        passive_stance_support: share of the needed stance torque a passive leg still produces, 0-1.
        stride_amplitude_sd: sd of the per-stride amplitude factor.
        noise_torque_sd_nm: sd of the joint torque noise in N·m.
        noise_correlation_s: its correlation time in s.
        gait_stiffness_per_s2, gait_damping_per_s: the wearer's feedback toward the intended gait.
        trunk_stiffness_per_s2, trunk_damping_per_s: the trunk's posture feedback.
    """

    mass_kg: float = EXPERIMENT_SUBJECT_MASS_KG
    height_m: float = EXPERIMENT_SUBJECT_HEIGHT_M
    torque_share_right: float = 0.0
    torque_share_left: float = 0.0
    passive_stance_support: float = 0.9
    stride_amplitude_sd: float = 0.03
    noise_torque_sd_nm: float = 0.8
    noise_correlation_s: float = 0.08
    gait_stiffness_per_s2: float = 100.0
    gait_damping_per_s: float = 20.0
    trunk_stiffness_per_s2: float = 100.0
    trunk_damping_per_s: float = 20.0

    def __post_init__(self) -> None:
        for name, low, high in (
            ("mass_kg", 20.0, 200.0),
            ("height_m", 1.0, 2.3),
            ("torque_share_right", 0.0, 1.0),
            ("torque_share_left", 0.0, 1.0),
            ("passive_stance_support", 0.0, 1.0),
            ("stride_amplitude_sd", 0.0, 0.3),
            ("noise_torque_sd_nm", 0.0, 20.0),
            ("noise_correlation_s", 1e-3, 10.0),
            ("gait_stiffness_per_s2", 0.0, 1e4),
            ("gait_damping_per_s", 0.0, 1e3),
            ("trunk_stiffness_per_s2", 1.0, 1e4),
            ("trunk_damping_per_s", 0.0, 1e3),
        ):
            value = getattr(self, name)
            if not math.isfinite(value) or not low <= value <= high:
                raise ParameterError(f"{name} must be within [{low}, {high}], got {value!r}")

    @property
    def passive(self) -> bool:
        """True when neither leg produces swing torque of its own (the paper's experiment)."""
        return self.torque_share_right == 0.0 and self.torque_share_left == 0.0
