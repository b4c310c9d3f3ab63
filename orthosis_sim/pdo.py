"""PDO payloads: SI values to saturated wire counts with the layout's scaling, and back."""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence

from cowalk.can_layout import PdoLayout

WIRE_RANGE = {
    "b": (-(1 << 7), (1 << 7) - 1),
    "B": (0, (1 << 8) - 1),
    "h": (-(1 << 15), (1 << 15) - 1),
    "H": (0, (1 << 16) - 1),
    "i": (-(1 << 31), (1 << 31) - 1),
    "I": (0, (1 << 32) - 1),
}
"""Counts each ``struct`` code can carry."""


def to_counts(value: float, scale: float, low: int, high: int) -> int:
    """Round ``value / scale`` to counts and saturate to [low, high] (never wrap); NaN gives 0.

    Args:
        value: SI value, or raw counts when ``scale`` is 0.
        scale: SI units per count; 0 for raw fields.
        low, high: the wire type's range.
    """
    counts = value / scale if scale else value
    if math.isnan(counts):
        return 0
    if counts >= high:
        return high
    if counts <= low:
        return low
    return round(counts)


class PdoEncoder:
    """Packs one PDO from SI values (raw counts for fields of scale 0), precompiled."""

    def __init__(self, layout: PdoLayout) -> None:
        """Args:
        layout: the PDO (``cowalk.can_layout``).
        """
        self.layout = layout
        self.cob_id = layout.cob_id
        self._struct = struct.Struct(layout.struct_format)
        self._fields = tuple((f.scale, *WIRE_RANGE[f.code]) for f in layout.fields)

    def counts(self, values: Sequence[float]) -> tuple[int, ...]:
        """The saturated wire counts of ``values`` (one per field)."""
        return tuple(to_counts(v, s, lo, hi) for v, (s, lo, hi) in zip(values, self._fields, strict=True))

    def pack_counts(self, counts: Sequence[int]) -> bytes:
        """The payload of counts already in range."""
        return self._struct.pack(*counts)

    def encode(self, values: Sequence[float]) -> bytes:
        """The payload of ``values``."""
        return self._struct.pack(*self.counts(values))


def decode(layout: PdoLayout, data: bytes) -> tuple[float, ...]:
    """SI values of a payload (raw counts for fields of scale 0).

    Raises:
        struct.error: the payload's length is not the layout's DLC.
    """
    raw = struct.unpack(layout.struct_format, data)
    return tuple(r * f.scale if f.scale else float(r) for r, f in zip(raw, layout.fields, strict=True))
