"""The binary telemetry batch of the bridge <-> server link."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from cowalk.wire import BATCH_HEADER, TelemetryBatch, WireError, decode_batch, encode_batch


@given(st.integers(0, 50), st.integers(1, 70), st.integers(0, 2**40))
def test_a_batch_round_trips_exactly(rows: int, columns: int, sequence: int) -> None:
    data = np.random.default_rng(rows * 100 + columns).normal(size=(rows, columns))
    data[0:1, 0:1] = np.nan if rows else data[0:1, 0:1]
    back = decode_batch(encode_batch(TelemetryBatch(sequence, data)), columns)
    assert back.sequence == sequence
    np.testing.assert_array_equal(back.rows, data)


def test_truncated_or_foreign_frames_are_refused_with_the_reason() -> None:
    frame = encode_batch(TelemetryBatch(3, np.ones((4, 5))))
    with pytest.raises(WireError, match="needs 180 bytes, got 179"):
        decode_batch(frame[:-1], 5)
    with pytest.raises(WireError, match="header"):
        decode_batch(frame[:5], 5)
    with pytest.raises(WireError, match="announced in hello"):
        decode_batch(frame, 6)
    with pytest.raises(WireError, match="expected"):
        decode_batch(b"XXXX" + frame[4:], 5)
    assert len(frame) == BATCH_HEADER.size + 4 * 5 * 8


def test_oversized_batches_are_refused() -> None:
    with pytest.raises(WireError, match="at most"):
        encode_batch(TelemetryBatch(0, np.zeros((1001, 2))))
