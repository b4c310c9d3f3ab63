"""The wearer's segments from Winter's anthropometric table, scaled by body mass and height.

Source: D. A. Winter, *Biomechanics and Motor Control of Human Movement*, 4th ed. (2009), Table 4.1
(segment mass / total mass, centre-of-mass position / segment length from the proximal end, radius of
gyration about the centre of mass / segment length) and Fig. 4.1 (segment lengths / height H):

============  ================================  ======  ==========  =========  ==============
segment       ends (proximal / distal)          mass    COM (prox)  k (COM)    length / H
============  ================================  ======  ==========  =========  ==============
HAT           greater trochanter / glenohum.    0.678   0.626       0.496      0.818 − 0.530
thigh         greater trochanter / fem. condyl  0.100   0.433       0.323      0.530 − 0.285
foot and leg  femoral condyles / med. malleolus 0.061   0.606       0.416      0.285 − 0.039
============  ================================  ======  ==========  =========  ==============

HAT = head, arms and trunk, one rigid body above the hip. The foot is lumped into the shank with
Winter's "foot and leg" row (its COM and gyration fractions are of the leg length, hence 0.606). The
three rows sum to the whole body: 0.678 + 2·(0.100 + 0.061) = 1.000.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cowalk.errors import ParameterError

EXPERIMENT_SUBJECT_MASS_KG = 62.0
"""Body mass of the paper's experiment subject (§IV)."""
EXPERIMENT_SUBJECT_HEIGHT_M = 1.70
"""Height of the paper's experiment subject (§IV)."""


@dataclass(frozen=True)
class SegmentFractions:
    """One row of Winter's Table 4.1 with its length from Fig. 4.1.

    Attributes:
        mass_fraction: segment mass over total body mass.
        com_fraction: distance of the COM from the proximal end over segment length.
        gyration_fraction: radius of gyration about the COM over segment length.
        length_fraction: segment length over body height.
    """

    mass_fraction: float
    com_fraction: float
    gyration_fraction: float
    length_fraction: float


HAT = SegmentFractions(0.678, 0.626, 0.496, 0.818 - 0.530)
"""Head, arms and trunk: greater trochanter to glenohumeral joint."""
THIGH = SegmentFractions(0.100, 0.433, 0.323, 0.530 - 0.285)
"""Thigh: greater trochanter to femoral condyles."""
SHANK_AND_FOOT = SegmentFractions(0.061, 0.606, 0.416, 0.285 - 0.039)
"""Foot and leg: femoral condyles to medial malleolus (foot lumped in)."""


@dataclass(frozen=True)
class WearerParameters:
    """The wearer's body size; defaults are the paper's experiment subject (170 cm, 62 kg).

    Attributes:
        mass_kg: total body mass in kg.
        height_m: standing height in m.
    """

    mass_kg: float = EXPERIMENT_SUBJECT_MASS_KG
    height_m: float = EXPERIMENT_SUBJECT_HEIGHT_M

    def __post_init__(self) -> None:
        if not np.isfinite(self.mass_kg) or not 10.0 <= self.mass_kg <= 300.0:
            raise ParameterError(f"mass_kg must be in [10, 300] kg, got {self.mass_kg!r}")
        if not np.isfinite(self.height_m) or not 0.8 <= self.height_m <= 2.5:
            raise ParameterError(f"height_m must be in [0.8, 2.5] m, got {self.height_m!r}")


@dataclass(frozen=True)
class Segment:
    """One rigid segment measured from its proximal joint along its axis.

    Attributes:
        mass_kg: mass in kg.
        length_m: joint-to-joint length in m.
        com_distance_m: distance of the COM from the proximal joint in m.
        inertia_kgm2: moment of inertia about the COM (sagittal axis) in kg·m².
    """

    mass_kg: float
    length_m: float
    com_distance_m: float
    inertia_kgm2: float


@dataclass(frozen=True)
class WearerSegments:
    """The wearer's three segments that move with the orthosis (per leg for thigh and shank).

    Attributes:
        hat: head-arms-trunk, proximal end at the hip, COM on the trunk axis above it.
        thigh: one thigh, proximal end at the hip.
        shank: one shank with the foot lumped in, proximal end at the knee.
    """

    hat: Segment
    thigh: Segment
    shank: Segment


def scale_segment(fractions: SegmentFractions, wearer: WearerParameters) -> Segment:
    """One Winter row scaled to a wearer.

    Args:
        fractions: the segment's row of Table 4.1.
        wearer: body mass and height.

    Returns:
        The segment with mass, length, COM distance and inertia ``m (k L)²`` in SI units.
    """
    mass_kg = fractions.mass_fraction * wearer.mass_kg
    length_m = fractions.length_fraction * wearer.height_m
    gyration_m = fractions.gyration_fraction * length_m
    return Segment(
        mass_kg=mass_kg,
        length_m=length_m,
        com_distance_m=fractions.com_fraction * length_m,
        inertia_kgm2=mass_kg * gyration_m**2,
    )


def wearer_segments(wearer: WearerParameters) -> WearerSegments:
    """The wearer's HAT, thigh and shank-with-foot scaled from Winter's Table 4.1.

    Args:
        wearer: body mass and height.

    Returns:
        The three segments in SI units.
    """
    return WearerSegments(
        hat=scale_segment(HAT, wearer),
        thigh=scale_segment(THIGH, wearer),
        shank=scale_segment(SHANK_AND_FOOT, wearer),
    )
