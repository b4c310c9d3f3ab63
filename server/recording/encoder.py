"""Turns sample blocks into MCAP message payloads: full-rate blocks, 50 Hz review samples, heel strikes.

Pure and single-threaded (the recorder's writer thread owns one). Rows are re-blocked into messages of
``BLOCK_SAMPLES`` samples whatever size the link delivers; a block never spans a gap in device time, so
``t0_ns + i·dt_ns`` is every sample's log time.
"""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from server.recording.channels import (
    BLOCK_CODING,
    BLOCK_SAMPLES,
    GAIT_EVENTS_TOPIC,
    HIP_HALF_WIDTH_M,
    POSE_DECIMATION,
    POSES_TOPIC,
    REVIEW_DECIMATION,
    SAMPLE_PERIOD_NS,
    THIGH_LENGTH_M,
    column_decimals,
    column_quantum,
    grouped_columns,
    pose_columns,
)

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
EncodedMessage = tuple[str, int, bytes]
"""(topic, log time in ns, JSON payload)."""

LEGS = ("left", "right")
_MAX_COUNT = 2.0**62


@dataclass(frozen=True)
class _Group:
    topic: str
    review_topic: str
    names: tuple[str, ...]
    indices: npt.NDArray[np.intp]
    scale: FloatArray
    decimals: tuple[int, ...]
    quantum: dict[str, float]


def _dumps(payload: object) -> bytes:
    return json.dumps(payload, separators=(",", ":"), allow_nan=False).encode()


def _delta_lists(scaled: FloatArray) -> list[list[int | None]]:
    """Rows of delta-coded integer counts: each row's first valid count, then the differences between
    consecutive valid counts; null where the value is missing (NaN) or not finite.

    Smooth 1 kHz signals change by a few counts per sample, so the deltas are short numbers that zstd
    packs about 30 % tighter than the counts themselves.
    """
    ok = np.isfinite(scaled) & (np.abs(scaled) < _MAX_COUNT)
    if ok.all():
        lists: list[list[int | None]] = np.diff(scaled.astype(np.int64), axis=1, prepend=0).tolist()
        return lists
    out: list[list[int | None]] = []
    for row, row_ok in zip(scaled, ok, strict=True):
        deltas = iter(np.diff(row[row_ok].astype(np.int64), prepend=0).tolist())
        out.append([next(deltas) if good else None for good in row_ok.tolist()])
    return out


def _transform(
    stamp: dict[str, int], parent: str, child: str, xyz: tuple[float, float, float], pitch_rad: float
) -> dict[str, object]:
    """A transform rotating about the lateral (y) axis by ``pitch_rad`` after translating by ``xyz`` (m)."""
    half = 0.5 * pitch_rad
    return {
        "timestamp": stamp,
        "parent_frame_id": parent,
        "child_frame_id": child,
        "translation": dict(zip("xyz", xyz, strict=True)),
        "rotation": {"x": 0.0, "y": math.sin(half), "z": 0.0, "w": math.cos(half)},
    }


def frame_transforms(log_time_ns: int, angles: FloatArray) -> dict[str, object]:
    """``foxglove.FrameTransforms`` of one sample (x forward, y left, z up).

    Args:
        log_time_ns: the sample's log time, ns.
        angles: torso (forward lean positive: pitch +θ), then (hip, knee) of the left and the right leg,
            rad, flexion positive: hip flexion swings the thigh forward relative to the torso (pitch −q_h),
            knee flexion the shank back relative to the thigh (pitch +q_k).
    """
    stamp = {"sec": log_time_ns // 1_000_000_000, "nsec": log_time_ns % 1_000_000_000}
    torso, *legs = (float(angle) for angle in angles)
    transforms = [_transform(stamp, "world", "torso", (0.0, 0.0, 0.0), torso)]
    for (leg, side), hip, knee in zip((("left", 1.0), ("right", -1.0)), legs[::2], legs[1::2], strict=True):
        hip_xyz = (0.0, side * HIP_HALF_WIDTH_M, 0.0)
        transforms.append(_transform(stamp, "torso", f"{leg}_thigh", hip_xyz, -hip))
        transforms.append(
            _transform(stamp, f"{leg}_thigh", f"{leg}_shank", (0.0, 0.0, -THIGH_LENGTH_M), knee)
        )
    return {"transforms": transforms}


class BlockEncoder:
    """Encodes one session's samples for a fixed column layout.

    Args:
        columns: the sample layout (from the first ``SampleBlock``).
        base_log_time_ns: log time of the first sample, ns since the Unix epoch.
    """

    def __init__(self, columns: Sequence[str], base_log_time_ns: int) -> None:
        self.columns = tuple(columns)
        index = {name: i for i, name in enumerate(self.columns)}
        self._groups = [
            _Group(
                topic=f"/{group}",
                review_topic=f"/review/{group}",
                names=names,
                indices=np.array([index[name] for name in names], dtype=np.intp),
                scale=np.array([10.0 ** column_decimals(name) for name in names]),
                decimals=tuple(column_decimals(name) for name in names),
                quantum={name: column_quantum(name) for name in names},
            )
            for group, names in grouped_columns(self.columns).items()
        ]
        self._time_index = index.get("time_s")
        self._pose_index = (
            (
                index["torso_angle_rad"],
                *(index[f"{leg}_{joint}_angle_rad"] for leg in LEGS for joint in ("hip", "knee")),
            )
            if pose_columns(self.columns)
            else None
        )
        self._stance_index = {leg: index.get(f"{leg}_stance") for leg in LEGS}
        self._last_stance: dict[str, bool | None] = dict.fromkeys(LEGS)
        self._strides = dict.fromkeys(LEGS, 0)
        self._base_ns = base_log_time_ns
        self._first_time_s: float | None = None
        self._samples_seen = 0
        self._pending_rows: list[FloatArray] = []
        self._pending_ns: list[IntArray] = []
        self._pending_count = 0
        self._last_ns: int | None = None
        self.samples_encoded = 0
        """Samples written into full-rate block messages so far."""

    def log_times_ns(self, rows: FloatArray) -> IntArray:
        """Log time of each row, ns: the first sample's log time plus the device time elapsed."""
        n = rows.shape[0]
        if self._time_index is None:
            ticks = np.arange(self._samples_seen, self._samples_seen + n, dtype=np.int64)
            return self._base_ns + ticks * SAMPLE_PERIOD_NS
        time_s = rows[:, self._time_index]
        if self._first_time_s is None:
            self._first_time_s = float(time_s[0])
        elapsed_ns = np.rint((time_s - self._first_time_s) * 1e9).astype(np.int64)
        return self._base_ns + elapsed_ns

    def add(self, rows: FloatArray) -> list[EncodedMessage]:
        """Encode a block's rows; returns the messages complete so far (full blocks, review, heel strikes)."""
        if rows.shape[0] == 0:
            return []
        log_ns = self.log_times_ns(rows)
        if self._last_ns is not None:
            log_ns = np.maximum(log_ns, self._last_ns)
        log_ns = np.maximum.accumulate(log_ns)  # log time never runs backwards within a topic
        messages = self._review(rows, log_ns)
        messages.extend(self._heel_strikes(rows, log_ns))
        messages.extend(self._poses(rows, log_ns))
        messages.extend(self._reblock(rows, log_ns))
        self._samples_seen += rows.shape[0]
        self._last_ns = int(log_ns[-1])
        return messages

    @property
    def pending_samples(self) -> int:
        """Samples held back for the next block message."""
        return self._pending_count

    def flush(self) -> list[EncodedMessage]:
        """The partial block held back, as messages (at a chunk end, pause or close)."""
        return self._emit_pending()

    def _reblock(self, rows: FloatArray, log_ns: IntArray) -> list[EncodedMessage]:
        messages: list[EncodedMessage] = []
        steps = np.diff(log_ns)
        breaks = np.flatnonzero(np.abs(steps - SAMPLE_PERIOD_NS) > SAMPLE_PERIOD_NS // 2) + 1
        if self._pending_count and abs(int(log_ns[0]) - self._pending_end_ns() - SAMPLE_PERIOD_NS) > (
            SAMPLE_PERIOD_NS // 2
        ):
            messages.extend(self._emit_pending())
        bounds = [0, *breaks.tolist(), rows.shape[0]]
        for start, stop in itertools.pairwise(bounds):
            if start > 0:
                messages.extend(self._emit_pending())
            position = start
            while position < stop:
                take = min(stop - position, BLOCK_SAMPLES - self._pending_count)
                self._pending_rows.append(rows[position : position + take])
                self._pending_ns.append(log_ns[position : position + take])
                self._pending_count += take
                position += take
                if self._pending_count == BLOCK_SAMPLES:
                    messages.extend(self._emit_pending())
        return messages

    def _pending_end_ns(self) -> int:
        return int(self._pending_ns[-1][-1])

    def _emit_pending(self) -> list[EncodedMessage]:
        if not self._pending_count:
            return []
        rows = np.concatenate(self._pending_rows) if len(self._pending_rows) > 1 else self._pending_rows[0]
        t0_ns = int(self._pending_ns[0][0])
        n = self._pending_count
        self._pending_rows, self._pending_ns, self._pending_count = [], [], 0
        self.samples_encoded += n
        messages = []
        for group in self._groups:
            scaled = np.rint(rows[:, group.indices].T * group.scale[:, None])
            payload = {
                "t0_ns": t0_ns,
                "dt_ns": SAMPLE_PERIOD_NS,
                "n": n,
                "quantum": group.quantum,
                "coding": BLOCK_CODING,
                "counts": dict(zip(group.names, _delta_lists(scaled), strict=True)),
            }
            messages.append((group.topic, t0_ns, _dumps(payload)))
        return messages

    def _review(self, rows: FloatArray, log_ns: IntArray) -> list[EncodedMessage]:
        first = (-self._samples_seen) % REVIEW_DECIMATION
        picks = np.arange(first, rows.shape[0], REVIEW_DECIMATION)
        messages: list[EncodedMessage] = []
        for group in self._groups:
            values = rows[picks][:, group.indices]
            rounded = np.rint(values * group.scale) / group.scale
            finite = np.isfinite(rounded)
            for pick, row, row_ok in zip(picks.tolist(), rounded.tolist(), finite, strict=True):
                items = zip(group.names, row, strict=True)
                sample = (
                    dict(items)
                    if row_ok.all()
                    else {
                        name: (value if ok else None)
                        for (name, value), ok in zip(items, row_ok.tolist(), strict=True)
                    }
                )
                messages.append((group.review_topic, int(log_ns[pick]), _dumps(sample)))
        return messages

    def _poses(self, rows: FloatArray, log_ns: IntArray) -> list[EncodedMessage]:
        if self._pose_index is None:
            return []
        first = (-self._samples_seen) % POSE_DECIMATION
        messages: list[EncodedMessage] = []
        for pick in range(first, rows.shape[0], POSE_DECIMATION):
            angles = rows[pick, self._pose_index]
            if not np.all(np.isfinite(angles)):
                continue
            messages.append(
                (POSES_TOPIC, int(log_ns[pick]), _dumps(frame_transforms(int(log_ns[pick]), angles)))
            )
        return messages

    def _heel_strikes(self, rows: FloatArray, log_ns: IntArray) -> list[EncodedMessage]:
        messages: list[EncodedMessage] = []
        for leg, column in self._stance_index.items():
            if column is None:
                continue
            stance = rows[:, column].astype(bool)
            previous = self._last_stance[leg]
            rising = np.flatnonzero(~stance[:-1] & stance[1:]) + 1
            if previous is False and stance[0]:
                rising = np.concatenate([[0], rising])
            self._last_stance[leg] = bool(stance[-1])
            for i in rising.tolist():
                time_s = float(rows[i, self._time_index]) if self._time_index is not None else None
                event = {"event": "heel_strike", "leg": leg, "time_s": time_s, "stride": self._strides[leg]}
                self._strides[leg] += 1
                messages.append((GAIT_EVENTS_TOPIC, int(log_ns[i]), _dumps(event)))
        messages.sort(key=lambda message: message[1])
        return messages
