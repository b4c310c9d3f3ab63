"""Winter's (2009) Appendix A normal-gait data, packaged with the domain (provenance: data/winter/README.md).

One stride is frames 28-97, heel strike to heel strike of the right foot. Frame 97 is the same gait event
as frame 28, so the periodic series drops it: 69 samples spanning 0.987 s.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from functools import cache
from importlib import resources

import numpy as np
import numpy.typing as npt

from cowalk.errors import DataError

FloatArray = npt.NDArray[np.float64]

WINTER_SUBJECT_MASS_KG = 56.7
"""Body mass of Winter's subject (Appendix A)."""
STRIDE_FIRST_FRAME = 28
"""Heel contact of the right foot (HCR) that opens the stride."""
STRIDE_LAST_FRAME = 97
"""The next HCR, closing the stride."""
TOE_OFF_FRAME = 70
"""Right toe-off (TOR) inside the stride: stance is frames 28-70."""
STRIDE_FILE = "winter_stride_flexion_positive.csv"

_STRIDE_COLUMNS = (
    "frame",
    "time_s",
    "in_stride",
    "hip_angle_deg",
    "hip_vel_rad_s",
    "knee_angle_deg",
    "knee_vel_rad_s",
    "hip_moment_Nm",
    "knee_moment_Nm",
)


@dataclass(frozen=True)
class WinterStride:
    """One stride, HCR (frame 28) to HCR (frame 97) inclusive: 70 samples, flexion positive.

    Attributes:
        frame: film frame numbers 28..97.
        time_s: time from the opening heel strike in s (printed to 3 decimals in the book).
        hip_angle_rad, knee_angle_rad: joint flexion angles in rad.
        hip_vel_rad_s, knee_vel_rad_s: the tabulated angular velocities in rad/s.
        hip_moment_nm, knee_moment_nm: net internal flexor moments of the 56.7 kg subject in N·m.
    """

    frame: npt.NDArray[np.int64]
    time_s: FloatArray
    hip_angle_rad: FloatArray
    knee_angle_rad: FloatArray
    hip_vel_rad_s: FloatArray
    knee_vel_rad_s: FloatArray
    hip_moment_nm: FloatArray
    knee_moment_nm: FloatArray

    @property
    def period_s(self) -> float:
        """Stride duration from the opening to the closing heel strike, 0.987 s."""
        return float(self.time_s[-1] - self.time_s[0])

    @property
    def phase(self) -> FloatArray:
        """Gait phase of each sample in [0, 1], by frame number (the film rate is uniform)."""
        span = STRIDE_LAST_FRAME - STRIDE_FIRST_FRAME
        return (self.frame - STRIDE_FIRST_FRAME).astype(np.float64) / span

    @property
    def toe_off_phase(self) -> float:
        """Gait phase of toe-off, 0.61."""
        return (TOE_OFF_FRAME - STRIDE_FIRST_FRAME) / (STRIDE_LAST_FRAME - STRIDE_FIRST_FRAME)


def parse_stride_csv(text: str) -> WinterStride:
    """Parse the flexion-positive stride table and keep frames 28-97.

    Args:
        text: the content of ``winter_stride_flexion_positive.csv``.

    Returns:
        The stride.

    Raises:
        DataError: a column is missing, a value is not a number, or frames are missing.
    """
    reader = csv.DictReader(io.StringIO(text))
    missing = [c for c in _STRIDE_COLUMNS if c not in (reader.fieldnames or [])]
    if missing:
        raise DataError(f"Winter stride table lacks columns {missing}; got {reader.fieldnames}")
    rows: list[list[float]] = []
    for line_no, row in enumerate(reader, start=2):
        try:
            rows.append([float(row[c]) for c in _STRIDE_COLUMNS])
        except (TypeError, ValueError) as exc:
            raise DataError(f"Winter stride table line {line_no}: expected numbers: {exc}") from exc
    table = np.array(rows, dtype=np.float64).reshape(-1, len(_STRIDE_COLUMNS))
    frames = table[:, 0].astype(np.int64)
    keep = (frames >= STRIDE_FIRST_FRAME) & (frames <= STRIDE_LAST_FRAME)
    expected = np.arange(STRIDE_FIRST_FRAME, STRIDE_LAST_FRAME + 1)
    if not np.array_equal(frames[keep], expected):
        raise DataError(
            f"Winter stride table must hold frames {STRIDE_FIRST_FRAME}-{STRIDE_LAST_FRAME} in order; "
            f"got {frames[keep].size} of {expected.size}"
        )
    stride = table[keep]
    if not np.all(stride[:, 2] == 1.0):
        raise DataError("Winter stride table: frames 28-97 must carry in_stride = 1")
    return WinterStride(
        frame=frames[keep],
        time_s=stride[:, 1] - stride[0, 1],
        hip_angle_rad=np.deg2rad(stride[:, 3]),
        hip_vel_rad_s=stride[:, 4],
        knee_angle_rad=np.deg2rad(stride[:, 5]),
        knee_vel_rad_s=stride[:, 6],
        hip_moment_nm=stride[:, 7],
        knee_moment_nm=stride[:, 8],
    )


@cache
def winter_stride() -> WinterStride:
    """The packaged stride, parsed once."""
    text = resources.files("cowalk").joinpath("data", "winter", STRIDE_FILE).read_text("utf-8")
    return parse_stride_csv(text)
