"""The DSP step of the simulator (``core.dsp_torques``) on a body the wearer holds still."""

import numpy as np
import pytest

from cowalk.controller import CONTROL_PERIOD_S, leg_gravity_torques
from cowalk.device import LEFT, RIGHT
from cowalk.dynamics import kernels
from cowalk.dynamics.parameters import combine_body_parameters
from cowalk.simulator import core
from cowalk.simulator.orthosis import SimulatedOrthosis, SimulationConfig
from cowalk.simulator.settings import DeviceSettings

DEVICE = combine_body_parameters(include_wearer=False)
SUBSTEPS = 10


STANCE = (0.3, 0.2)
"""Right hip and knee while standing, rad: the device leg would weigh 1.16 N·m at the hip in the air."""
SWING_POSES = ((0.5, 0.6), (0.2, 1.2))
"""Left hip and knee in the air, rad: the device leg weighs 1.72 / 0.06 N·m (hip / knee) in the first,
0.23 / 0.51 N·m in the second (shank far back)."""


def _held_still_belt_torques(
    config: SimulationConfig, swing: tuple[float, float], seconds: float = 1.0
) -> np.ndarray:
    """Hip and knee torque the belts give each leg after the DSP has run on a body held still.

    The right foot stands (its FSRs read stance) at ``STANCE``, the left leg is held in the air at
    ``swing`` (hip, knee in rad), the torso upright. The wearer holds every joint: only the pulleys move,
    ``I q̈_p = τ_p − S_p − F_p`` (the pulleys turn with the torso, which does not move), integrated at
    10 kHz under the DSP's 1 kHz torques. Returns ``[[right hip, right knee], [left hip, left knee]]``
    in N·m (what the joint torque sensors read).
    """
    sim = SimulatedOrthosis(config)
    s, c, p_model, p_plant, ref = sim._s, sim._c, sim._p_model, sim._p_plant, sim._ref
    s[core.S_STANCE_FLAG + RIGHT] = 1.0
    s[core.S_STANCE_FLAG + LEFT] = 0.0
    q = np.zeros(9)
    q[1:5] = (*STANCE, *swing)  # plant labelling: right stance, left swing
    for hip, knee, pulley_a, pulley_b in ((1, 2, 5, 6), (3, 4, 7, 8)):
        q[pulley_a] = q[hip] - DEVICE.gamma_a * q[knee]
        q[pulley_b] = q[hip] + DEVICE.gamma_b * q[knee]
    qd = np.zeros(9)
    inertia = np.array([DEVICE.pulley_a_inertia_kgm2, DEVICE.pulley_b_inertia_kgm2] * 2)
    meas, meas_rate, refs, tau_pulley = np.empty((2, 4)), np.empty((2, 4)), np.empty((2, 6)), np.empty(4)
    dt = CONTROL_PERIOD_S / SUBSTEPS
    for _ in range(round(seconds / CONTROL_PERIOD_S)):
        state = np.concatenate([q, qd])
        core._measure(state, RIGHT, meas, meas_rate)
        core.dsp_torques(state, s, c, p_model, ref, meas, meas_rate, refs, tau_pulley)
        for _ in range(SUBSTEPS):
            load = np.zeros(9)
            kernels.add_belt_torques(q, p_plant, load)
            kernels.add_friction_torques(qd, p_plant, load)
            qd[5:] += (tau_pulley - load[5:]) / inertia * dt  # physical [R_a, R_b, L_a, L_b] = q[5:9]
            q[5:] += qd[5:] * dt
    belt = np.zeros(9)
    kernels.add_belt_torques(q, p_plant, belt)
    return -belt[1:5].reshape(2, 2)


def _transparent(compensate: bool = True) -> SimulationConfig:
    settings = DeviceSettings(assistance_right=0.0, assistance_left=0.0, walking=False)
    return SimulationConfig(settings=settings, compensate_leg_gravity=compensate)


def _device_leg_gravity(hip_rad: float, knee_rad: float) -> np.ndarray:
    return np.array(leg_gravity_torques(0.0, hip_rad, knee_rad, 0.0, 0.0, 0.0, DEVICE.as_array())[:2])


@pytest.mark.parametrize("swing", SWING_POSES)
def test_at_zero_assistance_the_belts_carry_the_device_legs_weight_in_the_air(
    swing: tuple[float, float],
) -> None:
    gravity = _device_leg_gravity(*swing)
    assert np.abs(gravity).min() > 0.05
    with_it = _held_still_belt_torques(_transparent(), swing)
    without = _held_still_belt_torques(_transparent(compensate=False), swing)
    # At rest, 1 s after the 0.1 s handover, the critically damped 100 rad/s loop has nothing left to
    # settle: the belts hold exactly the stretch K⁻¹ J⁻ᵀ G.
    assert with_it[LEFT] == pytest.approx(gravity, abs=1e-6)
    assert without[LEFT] == pytest.approx([0.0, 0.0], abs=1e-6)


def test_a_standing_leg_is_left_to_the_ground() -> None:
    # The right foot reads stance: that leg's weight goes to the ground and gets no compensation.
    assert _device_leg_gravity(*STANCE)[0] == pytest.approx(1.16, abs=0.01)
    belts = _held_still_belt_torques(_transparent(), SWING_POSES[0])[RIGHT]
    assert belts == pytest.approx([0.0, 0.0], abs=1e-6)
