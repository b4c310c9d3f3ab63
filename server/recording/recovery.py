"""Crash recovery: a recording cut short (no footer) rewritten into a complete MCAP file.

A killed writer leaves every closed chunk intact and the open one cut; ``recover_recording`` copies
every record it can read (schemas, channels, messages, metadata) into a new file with a summary and
footer, then replaces the original.
"""

from __future__ import annotations

import logging
import os
import struct
import zlib
from pathlib import Path

import zstandard
from mcap.exceptions import McapError
from mcap.records import Channel, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from server.recording.errors import UnreadableRecordingError

logger = logging.getLogger(__name__)

MCAP_MAGIC = b"\x89MCAP0\r\n"
RECOVERY_CHUNK_SIZE_BYTES = 4 * 1024 * 1024
_TRUNCATION_ERRORS = (McapError, EOFError, struct.error, ValueError, zlib.error, zstandard.ZstdError, OSError)


def has_footer(path: Path) -> bool:
    """Whether ``path`` ends with the MCAP magic that follows the footer (a finished file)."""
    try:
        size = path.stat().st_size
        if size < 2 * len(MCAP_MAGIC):
            return False
        with path.open("rb") as stream:
            stream.seek(size - len(MCAP_MAGIC))
            return stream.read(len(MCAP_MAGIC)) == MCAP_MAGIC
    except FileNotFoundError:
        return False


def _copy_readable(source: Path, writer: Writer) -> tuple[int, bool]:
    """Copies records until the data ends or is cut; returns (messages copied, header seen)."""
    schema_ids: dict[int, int] = {}
    channel_ids: dict[int, int] = {}
    messages = 0
    started = False
    with source.open("rb") as stream:
        try:
            for record in StreamReader(stream, skip_magic=False).records:
                if isinstance(record, Header):
                    writer.start(profile=record.profile, library=record.library)
                    started = True
                elif isinstance(record, Schema) and record.id not in schema_ids:
                    schema_ids[record.id] = writer.register_schema(record.name, record.encoding, record.data)
                elif isinstance(record, Channel) and record.id not in channel_ids:
                    schema_id = schema_ids.get(record.schema_id, 0)
                    channel_ids[record.id] = writer.register_channel(
                        record.topic, record.message_encoding, schema_id, record.metadata
                    )
                elif isinstance(record, Message) and record.channel_id in channel_ids:
                    channel_id = channel_ids[record.channel_id]
                    data, log_time, publish_time = record.data, record.log_time, record.publish_time
                    writer.add_message(channel_id, log_time, data, publish_time, record.sequence)
                    messages += 1
                elif isinstance(record, Metadata):
                    writer.add_metadata(record.name, record.metadata)
                elif isinstance(record, Footer):
                    break
        except _TRUNCATION_ERRORS as error:
            logger.info("recording %s: data ends cut (%s); keeping what came before", source, error)
    return messages, started


def recover_recording(path: Path) -> Path:
    """Rewrites a truncated recording into a valid one in place (a finished file is left alone).

    Args:
        path: the recording.

    Returns:
        ``path``, now ending with a summary and footer.

    Raises:
        UnreadableRecordingError: not even the MCAP header can be read.
    """
    if has_footer(path):
        return path
    temporary = path.with_name(path.name + ".recovering")
    with temporary.open("wb") as stream:
        writer = Writer(stream, chunk_size=RECOVERY_CHUNK_SIZE_BYTES, compression=CompressionType.ZSTD)
        messages, started = _copy_readable(path, writer)
        if started:
            writer.finish()  # type: ignore[no-untyped-call]  # mcap leaves it unannotated
            stream.flush()
            os.fsync(stream.fileno())
    if not started:
        temporary.unlink(missing_ok=True)
        raise UnreadableRecordingError(f"{path} holds no readable MCAP header")
    os.replace(temporary, path)
    logger.info("recording %s recovered: %s messages kept", path, messages)
    return path
