"""``SessionRecorder``: a hub subscriber that writes one session's MCAP file live on its own thread.

``on_samples`` / ``on_event`` only queue (bounded; a full queue drops and counts, and raises a
``recorder_trouble`` event, rate-limited). The writer thread encodes (``BlockEncoder``) and writes
zstd-compressed chunks; a chunk is closed (and fsync'ed) once it holds ``CHUNK_DATA_S`` of samples or
has been open that long, and the partial block is written after ``IDLE_FLUSH_S`` without samples. A
crash therefore loses at most the open chunk plus the partial block held back:
``CHUNK_DATA_S`` + ``BLOCK_SAMPLES`` / 1 kHz = 1.1 s of data (plus whatever still waits in the queue,
normally nothing).
"""

from __future__ import annotations

import json
import logging
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from importlib import metadata as package_metadata
from typing import Any, BinaryIO

from mcap.writer import CompressionType, Writer

from server.live.hub import SampleBlock
from server.recording.channels import (
    SETTING_CHANGES_TOPIC,
    ChannelSpec,
    event_channels,
    event_topic,
    sample_channels,
)
from server.recording.encoder import BlockEncoder, EncodedMessage
from server.recording.queued import QueuedWorker, TroubleCallback

logger = logging.getLogger(__name__)

SAMPLE_RATE_HZ = 1000
CHUNK_DATA_S = 1.0
"""A chunk is closed once it holds this many seconds of samples (at ``SAMPLE_RATE_HZ``) or has been open
this long (wall clock), whichever comes first: the crash-loss bound, s."""
CHUNK_SIZE_BYTES = 8 * 1024 * 1024
"""Upper bound of an uncompressed chunk; 1 s of data is about 0.4 MB, so the time bound rules."""
IDLE_FLUSH_S = 1.0
"""Without new samples for this long (wall clock, s), the open chunk is closed."""
QUEUE_MAX_ITEMS = 1024
"""Queue bound in blocks and events (at 20-sample blocks, 20 s of data)."""
RECORDER_TROUBLE = "recorder_trouble"


def software_version() -> str:
    """The installed ``cowalk`` version (``unknown`` when running from an uninstalled tree)."""
    try:
        return package_metadata.version("cowalk")
    except package_metadata.PackageNotFoundError:
        return "unknown"


@dataclass(frozen=True)
class SessionInfo:
    """What the recording's ``session`` metadata record holds.

    Attributes:
        session_id: the therapy session.
        device_id: the device's id on this server.
        patient_pseudonym: the patient's pseudonym (never a name).
        device_serial: the device's serial number.
        settings_at_start: the settings when the session started (assistance %, gait speed/period).
        started_at: ISO 8601 UTC time the session started.
    """

    session_id: int
    device_id: int
    patient_pseudonym: str = ""
    device_serial: str = ""
    settings_at_start: dict[str, Any] = field(default_factory=dict)
    started_at: str = ""

    def metadata(self) -> dict[str, str]:
        """The metadata record's string map."""
        return {
            "session_id": str(self.session_id),
            "device_id": str(self.device_id),
            "patient_pseudonym": self.patient_pseudonym,
            "device_serial": self.device_serial,
            "settings_at_start": json.dumps(self.settings_at_start, sort_keys=True, default=str),
            "started_at": self.started_at,
            "software_version": software_version(),
        }


@dataclass(frozen=True)
class RecordingStats:
    """Counts of a recording (samples at 1 kHz)."""

    samples_received: int
    samples_written: int
    samples_dropped: int
    blocks_dropped: int
    blocks_rejected: int
    messages_written: int
    chunks_closed: int


@dataclass(frozen=True)
class SettingChangeRecord:
    """One setting change for ``/setting_changes``: its body and its request time (ns since the epoch)."""

    requested_at_ns: int
    body: dict[str, Any]


@dataclass(frozen=True)
class _Event:
    body: dict[str, Any]
    log_time_ns: int


_Item = SampleBlock | _Event


def _samples_in(item: _Item) -> int:
    return int(item.rows.shape[0]) if isinstance(item, SampleBlock) else 0


def _event_bytes(event: dict[str, Any]) -> bytes:
    try:
        return json.dumps(event, separators=(",", ":"), allow_nan=False, default=str).encode()
    except ValueError:  # NaN/inf in an event: keep it readable by strict JSON parsers
        return json.dumps({"kind": event.get("kind"), "repr": repr(event)}).encode()


class SessionRecorder:
    """Writes one session to an MCAP stream; subscribe it to the hub after ``start()``.

    Args:
        stream: a binary stream opened for writing; the recorder closes it.
        info: the session's metadata.
        on_trouble: told (at most once a second) when samples are dropped, with a ``recorder_trouble``
            event; the service publishes it on the hub.
        max_queue_items: queue bound.
        chunk_data_s: device time per chunk, s.
        fsync: fsync after every chunk (power-loss safety; a killed process loses nothing written).
        clock_ns: wall clock in ns since the epoch (log time of the first sample and of events).
    """

    def __init__(
        self,
        stream: BinaryIO,
        info: SessionInfo,
        *,
        on_trouble: TroubleCallback | None = None,
        max_queue_items: int = QUEUE_MAX_ITEMS,
        chunk_data_s: float = CHUNK_DATA_S,
        fsync: bool = True,
        clock_ns: Callable[[], int] = time.time_ns,
    ) -> None:
        self.info = info
        self._stream = stream
        self._writer = Writer(stream, chunk_size=CHUNK_SIZE_BYTES, compression=CompressionType.ZSTD)
        self._on_trouble = on_trouble
        self._chunk_data_s = chunk_data_s
        self._chunk_max_samples = round(chunk_data_s * SAMPLE_RATE_HZ)
        self._fsync = fsync
        self._clock_ns = clock_ns
        self._worker: QueuedWorker[_Item] = QueuedWorker(
            f"recorder-session-{info.session_id}",
            self._handle,
            max_queue_items,
            idle=self._idle,
            on_trouble=self._trouble,
            size_of=_samples_in,
        )
        self._channels: dict[str, int] = {}
        self._sequence: dict[int, int] = {}
        self._encoder: BlockEncoder | None = None
        self._chunk_opened_s: float | None = None
        self._chunk_samples = 0
        self._last_sample_s = time.monotonic()
        self._samples_received = 0
        self._blocks_rejected = 0
        self._messages = 0
        self._chunks = 0
        self._closed = False

    def start(self) -> None:
        """Writes the header, the event channels and the session metadata, and starts the writer thread."""
        self._writer.start(profile="", library=f"cowalk-server {software_version()}")
        for spec in event_channels():
            self._register(spec)
        self._writer.add_metadata("session", self.info.metadata())
        self._close_chunk()
        self._worker.start()

    # --- hub side: only queue -------------------------------------------------------------------
    def on_samples(self, device_id: int, block: SampleBlock) -> None:
        """Queues a block (never blocks; dropped and counted if the queue is full)."""
        self._samples_received += block.rows.shape[0]
        self._worker.offer(block)

    def on_event(self, device_id: int, event: dict[str, Any]) -> None:
        """Queues an event with its receive time as log time."""
        self._worker.offer(_Event(dict(event), self._clock_ns()))

    # --- writer thread ----------------------------------------------------------------------------
    def _handle(self, item: _Item) -> None:
        if isinstance(item, _Event):
            self._write([(event_topic(item.body), item.log_time_ns, _event_bytes(item.body))])
            self._maybe_close_chunk()
            return
        self._last_sample_s = time.monotonic()
        if self._encoder is None:
            self._encoder = BlockEncoder(item.columns, self._clock_ns())
            for spec in sample_channels(item.columns):
                self._register(spec)
        elif item.columns != self._encoder.columns:
            self._blocks_rejected += 1
            if self._blocks_rejected == 1:
                logger.error(
                    "session %s: a block's columns changed mid-session (%s columns, expected %s); "
                    "such blocks are not recorded",
                    self.info.session_id,
                    len(item.columns),
                    len(self._encoder.columns),
                )
            return
        self._write(self._encoder.add(item.rows))
        self._chunk_samples += item.rows.shape[0]
        self._maybe_close_chunk()

    def _maybe_close_chunk(self) -> None:
        """Closes the chunk once it holds ``chunk_data_s`` of samples, or has been open that long."""
        if self._chunk_opened_s is None:
            return
        if self._chunk_samples >= self._chunk_max_samples or (
            time.monotonic() - self._chunk_opened_s >= self._chunk_data_s
        ):
            self._close_chunk()

    def _idle(self) -> None:
        if self._chunk_opened_s is None and not (self._encoder and self._encoder.pending_samples):
            return
        if time.monotonic() - self._last_sample_s >= IDLE_FLUSH_S and self._encoder is not None:
            self._write(self._encoder.flush())  # no samples for a while: the partial block too
        if self._chunk_opened_s is not None:
            self._maybe_close_chunk()

    def _register(self, spec: ChannelSpec) -> None:
        schema_id = self._writer.register_schema(spec.schema_name, "jsonschema", spec.schema_bytes)
        channel_id = self._writer.register_channel(spec.topic, "json", schema_id)
        self._channels[spec.topic] = channel_id
        self._sequence[channel_id] = 0

    def _write(self, messages: list[EncodedMessage]) -> None:
        for topic, log_time_ns, payload in messages:
            channel_id = self._channels[topic]
            sequence = self._sequence[channel_id]
            self._sequence[channel_id] = sequence + 1
            self._writer.add_message(channel_id, log_time_ns, payload, log_time_ns, sequence)
        if messages and self._chunk_opened_s is None:
            self._chunk_opened_s = time.monotonic()
        self._messages += len(messages)

    def _close_chunk(self) -> None:
        self._writer.flush()  # type: ignore[no-untyped-call]  # mcap leaves it unannotated
        if self._fsync:
            os.fsync(self._stream.fileno())
        if self._chunk_opened_s is not None:
            self._chunks += 1
        self._chunk_opened_s = None
        self._chunk_samples = 0

    def _trouble(self, totals: dict[str, Any]) -> None:
        event = {"type": RECORDER_TROUBLE, "session_id": self.info.session_id, **totals}
        if self._on_trouble is not None:
            self._on_trouble(event)

    def _write_setting_changes(self, changes: Sequence[SettingChangeRecord]) -> None:
        last_ns = 0
        for change in sorted(changes, key=lambda item: item.requested_at_ns):
            last_ns = max(last_ns, change.requested_at_ns)
            self._write([(SETTING_CHANGES_TOPIC, last_ns, _event_bytes(change.body))])

    # --- owner side -------------------------------------------------------------------------------
    @property
    def stats(self) -> RecordingStats:
        """Counts so far (exact once closed)."""
        return RecordingStats(
            samples_received=self._samples_received,
            samples_written=self._encoder.samples_encoded if self._encoder else 0,
            samples_dropped=self._worker.dropped_samples,
            blocks_dropped=self._worker.dropped_items,
            blocks_rejected=self._blocks_rejected,
            messages_written=self._messages,
            chunks_closed=self._chunks,
        )

    def wait_idle(self, timeout_s: float = 10.0) -> bool:
        """Waits until the writer has handled everything queued; False on timeout."""
        return self._worker.wait_idle(timeout_s)

    def close(self, setting_changes: Sequence[SettingChangeRecord] = ()) -> RecordingStats:
        """Drains the queue, writes the last block, the setting changes, a ``recording`` metadata record
        and the summary.

        Unsubscribe from the hub first. Idempotent.

        Args:
            setting_changes: the session's setting changes (from the database) for ``/setting_changes``.

        Returns:
            The final counts.
        """
        if self._closed:
            return self.stats
        self._worker.close()
        if self._encoder is not None:
            self._write(self._encoder.flush())
        self._write_setting_changes(setting_changes)
        stats = self.stats
        self._writer.add_metadata("recording", {name: str(value) for name, value in asdict(stats).items()})
        self._writer.finish()  # type: ignore[no-untyped-call]
        self._stream.close()
        self._closed = True
        logger.info(
            "session %s recorded: %s samples written, %s dropped, %s chunks",
            self.info.session_id,
            stats.samples_written,
            stats.samples_dropped,
            stats.chunks_closed,
        )
        return stats
