"""The bridge <-> server link's binary telemetry batch (shared by both ends).

Text frames are the typed messages of ``cowalk.link_protocol``. Telemetry travels in binary frames:
a fixed little-endian header, then ``rows × columns`` float64 values row-major. The columns are named
once per connection in the ``hello`` message, so the batch carries numbers only.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from cowalk.errors import CowalkError
from cowalk.link_protocol import PROTOCOL_VERSION

FloatArray = npt.NDArray[np.float64]
__all__ = [
    "BATCH_HEADER",
    "BATCH_MAGIC",
    "MAX_BATCH_ROWS",
    "PROTOCOL_VERSION",
    "TelemetryBatch",
    "WireError",
    "decode_batch",
    "encode_batch",
]

BATCH_MAGIC = b"CWTB"
BATCH_HEADER = struct.Struct("<4sHHIQ")
"""magic, protocol version, column count, row count, sequence number of the batch."""
MAX_BATCH_ROWS = 1000
"""A batch holds at most one second of samples."""


class WireError(CowalkError):
    """A link message that does not follow the protocol."""


@dataclass(frozen=True)
class TelemetryBatch:
    """Consecutive samples of one device.

    Attributes:
        sequence: batch number since the connection opened (gaps mean lost batches).
        rows: (n, columns) float64 samples, columns as named in the connection's ``hello``.
    """

    sequence: int
    rows: FloatArray


def encode_batch(batch: TelemetryBatch) -> bytes:
    """The binary frame of a batch.

    Raises:
        WireError: not a 2-D array, or more than ``MAX_BATCH_ROWS`` rows.
    """
    rows = np.ascontiguousarray(batch.rows, dtype="<f8")
    if rows.ndim != 2 or rows.shape[0] > MAX_BATCH_ROWS:
        raise WireError(f"a batch is a 2-D array of at most {MAX_BATCH_ROWS} rows, got shape {rows.shape}")
    header = BATCH_HEADER.pack(BATCH_MAGIC, PROTOCOL_VERSION, rows.shape[1], rows.shape[0], batch.sequence)
    return header + rows.tobytes()


def decode_batch(frame: bytes, n_columns: int) -> TelemetryBatch:
    """Parse a binary frame, checking it against the column count the ``hello`` gave.

    Raises:
        WireError: truncated, wrong magic or version, wrong column count, or a length that does not add up.
    """
    if len(frame) < BATCH_HEADER.size:
        raise WireError(f"a telemetry batch needs a {BATCH_HEADER.size}-byte header, got {len(frame)} bytes")
    magic, version, columns, rows, sequence = BATCH_HEADER.unpack_from(frame)
    if magic != BATCH_MAGIC or version != PROTOCOL_VERSION:
        raise WireError(f"expected a {BATCH_MAGIC!r} v{PROTOCOL_VERSION} batch, got {magic!r} v{version}")
    if columns != n_columns:
        raise WireError(f"expected {n_columns} columns as announced in hello, got {columns}")
    if rows > MAX_BATCH_ROWS:
        raise WireError(f"a batch holds at most {MAX_BATCH_ROWS} rows, got {rows}")
    expected = BATCH_HEADER.size + rows * columns * 8
    if len(frame) != expected:
        raise WireError(f"a batch of {rows}x{columns} needs {expected} bytes, got {len(frame)}")
    data = np.frombuffer(frame, dtype="<f8", offset=BATCH_HEADER.size).reshape(rows, columns)
    return TelemetryBatch(sequence=sequence, rows=data.astype(np.float64, copy=True))
