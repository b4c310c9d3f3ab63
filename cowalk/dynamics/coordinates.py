"""Generalised coordinates of the orthosis + wearer model (paper Eq. 9) and the state layout.

``q = [q_u, q_h^st, q_k^st, q_h^sw, q_k^sw, q_a^st, q_b^st, q_a^sw, q_b^sw]`` in rad.

Angle convention (sagittal plane seen from the wearer's right, x forward, y up): every absolute angle θ
is a counter-clockwise rotation from the upright standing pose. ``q_u = θ_u`` is the torso's absolute
angle, zero upright and positive leaning *backwards*; ``q_h = θ_thigh − θ_u`` (flexion positive, Eq. 2),
``q_k = −(θ_shank − θ_thigh)`` (flexion positive, Eq. 2), ``q_p = θ_pulley − θ_u`` (Eq. 3). So
θ_thigh = q_u + q_h and θ_shank = q_u + q_h − q_k. The stance ankle is a fixed pivot at the origin.

The simulator state is the 18-vector ``[q, q̇]`` (rad, rad/s).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from cowalk.dynamics._generated import NUM_DOF
from cowalk.errors import CowalkError

FloatArray = npt.NDArray[np.float64]

TORSO = 0
HIP_STANCE = 1
KNEE_STANCE = 2
HIP_SWING = 3
KNEE_SWING = 4
PULLEY_A_STANCE = 5
PULLEY_B_STANCE = 6
PULLEY_A_SWING = 7
PULLEY_B_SWING = 8
JOINTS = slice(0, 5)
"""q_j of Eq. 9: torso, stance hip and knee, swing hip and knee."""
PULLEYS = slice(5, 9)
"""q_p of Eq. 9: stance pulleys A, B, swing pulleys A, B."""
NUM_JOINT_COORDINATES = 5
NUM_PULLEY_COORDINATES = 4
STATE_SIZE = 2 * NUM_DOF
COORDINATE_NAMES: tuple[str, ...] = (
    "torso_rad",
    "hip_stance_rad",
    "knee_stance_rad",
    "hip_swing_rad",
    "knee_swing_rad",
    "pulley_a_stance_rad",
    "pulley_b_stance_rad",
    "pulley_a_swing_rad",
    "pulley_b_swing_rad",
)
SEGMENT_NAMES: tuple[str, ...] = (
    "torso",
    "thigh_stance",
    "shank_stance",
    "thigh_swing",
    "shank_swing",
    "pulley_a_stance",
    "pulley_b_stance",
    "pulley_a_swing",
    "pulley_b_swing",
)
"""Rows of ``absolute_angles_rad``."""

ABSOLUTE_FROM_GENERALISED = np.array(
    [
        [1, 0, 0, 0, 0, 0, 0, 0, 0],
        [1, 1, 0, 0, 0, 0, 0, 0, 0],
        [1, 1, -1, 0, 0, 0, 0, 0, 0],
        [1, 0, 0, 1, 0, 0, 0, 0, 0],
        [1, 0, 0, 1, -1, 0, 0, 0, 0],
        [1, 0, 0, 0, 0, 1, 0, 0, 0],
        [1, 0, 0, 0, 0, 0, 1, 0, 0],
        [1, 0, 0, 0, 0, 0, 0, 1, 0],
        [1, 0, 0, 0, 0, 0, 0, 0, 1],
    ],
    dtype=np.float64,
)
"""Absolute angles (``SEGMENT_NAMES``) = this @ q, Eq. 2-3; also maps rates."""


class StateShapeError(CowalkError, ValueError):
    """A coordinate, velocity, torque or state vector has the wrong shape or non-finite entries."""


def as_vector(values: npt.ArrayLike, size: int, name: str) -> FloatArray:
    """A contiguous float64 copy of ``values`` checked to be a finite vector of ``size`` entries.

    Args:
        values: array-like input.
        size: required length.
        name: what the vector is, for the error message.

    Returns:
        The vector as a new float64 array.

    Raises:
        StateShapeError: wrong shape or a NaN/inf entry.
    """
    array = np.array(values, dtype=np.float64)
    if array.shape != (size,):
        raise StateShapeError(f"{name} must have shape ({size},), got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise StateShapeError(f"{name} must be finite, got {array}")
    return array


def absolute_angles_rad(q: npt.ArrayLike) -> FloatArray:
    """Absolute angles of torso, thighs, shanks and pulleys (``SEGMENT_NAMES``), Eq. 2-3.

    Args:
        q: generalised coordinates in rad (9,).

    Returns:
        (9,) absolute angles in rad, counter-clockwise from upright.
    """
    return ABSOLUTE_FROM_GENERALISED @ as_vector(q, NUM_DOF, "q")
