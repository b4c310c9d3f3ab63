"""Sagittal-plane positions of the joints (for the 3D view and swing-foot ground detection)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from cowalk.dynamics import _generated as gen
from cowalk.dynamics.coordinates import as_vector
from cowalk.dynamics.parameters import BodyParameters

FloatArray = npt.NDArray[np.float64]
N = gen.NUM_DOF


@dataclass(frozen=True)
class SagittalPose:
    """Joint positions in m, frame at the stance ankle: x forward, y up. Each is a (2,) array.

    Attributes:
        hip_m: hip axis (pulleys A and B).
        knee_stance_m: stance knee.
        knee_swing_m: swing knee.
        ankle_stance_m: stance ankle, the pivot (always the origin).
        ankle_swing_m: swing ankle; its y is the swing foot's height above the stance ankle.
    """

    hip_m: FloatArray
    knee_stance_m: FloatArray
    knee_swing_m: FloatArray
    ankle_stance_m: FloatArray
    ankle_swing_m: FloatArray


def forward_kinematics(q: npt.ArrayLike, params: BodyParameters) -> SagittalPose:
    """Positions of hip, both knees and both ankles.

    Args:
        q: generalised coordinates (9,) in rad.
        params: combined bodies (link lengths).

    Returns:
        The pose in the stance-ankle frame.
    """
    points = gen.point_positions(as_vector(q, N, "q"), params.as_array())
    rows = {name: points[i].copy() for i, name in enumerate(gen.POINT_NAMES)}
    return SagittalPose(
        hip_m=rows["hip"],
        knee_stance_m=rows["knee_stance"],
        knee_swing_m=rows["knee_swing"],
        ankle_stance_m=np.zeros(2),
        ankle_swing_m=rows["ankle_swing"],
    )


def swing_ankle_velocity(q: npt.ArrayLike, qd: npt.ArrayLike, params: BodyParameters) -> FloatArray:
    """Velocity of the swing ankle in m/s (2,), x forward, y up (negative y: descending)."""
    jacobian = gen.swing_ankle_jacobian(as_vector(q, N, "q"), params.as_array())
    return jacobian @ as_vector(qd, N, "qd")


def body_com_positions(q: npt.ArrayLike, params: BodyParameters) -> FloatArray:
    """Centres of mass of ``BODY_NAMES`` (torso, thighs, shanks, hip point) in m, (6, 2)."""
    return gen.body_com_positions(as_vector(q, N, "q"), params.as_array())
