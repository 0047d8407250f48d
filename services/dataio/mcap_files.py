"""MCAP files: one channel per key expression, msgpack payloads exactly as received.

Each channel's schema is the model's pydantic JSON Schema (``jsonschema`` encoding), so Foxglove
or the ``mcap`` CLI can list and describe the streams. Used by the recorder (writing runs) and the
tracker bridge and session tools (reading and writing recorded sessions).
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from mcap.reader import make_reader
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from schemas.keys import parse_key

MESSAGE_ENCODING = "msgpack"
SCHEMA_ENCODING = "jsonschema"


@dataclass(frozen=True)
class RecordedMessage:
    topic: str
    payload: bytes
    log_time_ns: int
    publish_time_ns: int
    schema_name: str


class McapRecording:
    """An MCAP file being written; ``flush`` hands everything written to the OS so a kill loses
    nothing before it.

    Chunked (zstd, indexed) by default. ``chunked=False`` writes each message as its own record:
    for a writer that flushes after every message, where a chunk per message would cost a
    compression call and an in-memory chunk index entry each (the index is only written at the
    end, so it grew for the whole run: 4.6 MB/min at 34 Hz in a 10-min soak). Readers read it linearly."""

    def __init__(self, path: Path | str, chunk_size: int = 256 * 1024, chunked: bool = True) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file: IO[bytes] = open(self.path, "wb")
        self._writer = Writer(
            self._file, chunk_size=chunk_size, compression=CompressionType.ZSTD, use_chunking=chunked
        )
        self._writer.start(profile="", library="hapticflow")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._sequence: dict[str, int] = {}
        self.messages = 0
        self._closed = False

    def _channel(self, topic: str) -> int:
        channel = self._channels.get(topic)
        if channel is not None:
            return channel
        model = parse_key(topic).model
        name = model.schema_id() if model is not None else "unknown"  # type: ignore[attr-defined]
        schema = self._schemas.get(name)
        if schema is None:
            data = json.dumps(model.model_json_schema()).encode() if model is not None else b"{}"
            schema = self._writer.register_schema(name=name, encoding=SCHEMA_ENCODING, data=data)
            self._schemas[name] = schema
        channel = self._writer.register_channel(
            topic=topic, message_encoding=MESSAGE_ENCODING, schema_id=schema
        )
        self._channels[topic] = channel
        return channel

    def write(self, topic: str, payload: bytes, log_time_ns: int, publish_time_ns: int | None = None) -> None:
        channel = self._channel(topic)
        seq = self._sequence.get(topic, 0)
        self._sequence[topic] = seq + 1
        self._writer.add_message(
            channel_id=channel,
            log_time=log_time_ns,
            data=payload,
            publish_time=publish_time_ns if publish_time_ns is not None else log_time_ns,
            sequence=seq,
        )
        self.messages += 1

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        self._writer.add_metadata(name, data)

    def flush(self) -> None:
        """Close the current chunk (if chunked) and hand everything to the OS: a killed process
        loses nothing before."""
        self._writer.flush()
        self._file.flush()

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._writer.finish()
            self._file.close()


def read_messages(path: Path | str, topics: tuple[str, ...] | None = None) -> Iterator[RecordedMessage]:
    """Messages in file (= arrival) order; a file whose writer was killed yields what it holds."""
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f, skip_magic=False).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message):
                    channel = channels[record.channel_id]
                    if topics is not None and channel.topic not in topics:
                        continue
                    schema = schemas.get(channel.schema_id)
                    yield RecordedMessage(
                        topic=channel.topic,
                        payload=record.data,
                        log_time_ns=record.log_time,
                        publish_time_ns=record.publish_time,
                        schema_name=schema.name if schema else "",
                    )
        except Exception as exc:
            if not _is_truncation(exc):
                raise


def _is_truncation(exc: Exception) -> bool:
    name = type(exc).__name__
    return name in {"EndOfFile", "RecordLengthLimitExceeded", "InvalidMagic", "StructError"} or isinstance(
        exc, EOFError
    )


def read_metadata(path: Path | str) -> dict[str, dict[str, str]]:
    with open(path, "rb") as f:
        reader = make_reader(f)
        return {m.name: dict(m.metadata) for m in reader.iter_metadata()}


def describe(path: Path | str) -> dict[str, Any]:
    counts: dict[str, int] = {}
    for m in read_messages(path):
        counts[m.topic] = counts.get(m.topic, 0) + 1
    return {"path": str(path), "channels": counts}
