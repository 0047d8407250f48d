"""MCAP files: one channel per key expression, each message as JSON with its model's JSON Schema.

Every MCAP tool decodes them (Foxglove, Lichtblick, ``mcap cat --json``): ``json`` message
encoding, the model's pydantic JSON Schema (``jsonschema`` encoding) as the channel's schema, zstd
chunks unless the writer flushes per message. The wire stays msgpack, and the JSON is canonical
(``schemas.codec.to_json``): reading a message back gives the msgpack bytes the run published,
byte for byte (``RecordedMessage.payload``). A payload the recorder could not decode is kept raw,
on a channel of its own (``raw/<key>``, encoding ``application/octet-stream``, no schema), so
nothing received is lost. Files of before (``msgpack`` channels) still read the same.
A file that does not read is a ``BadFile`` naming where and why (``services.dataio.errors``).
Used by the recorder (runs) and the tracker bridge and session tools (sessions).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any, NoReturn, TypeVar

from mcap.reader import make_reader
from mcap.records import Channel, Message, Schema
from mcap.writer import CompressionType, Writer
from pydantic import BaseModel

from schemas.codec import JSON_ENCODING, DecodeError, Rejection, decode, decode_json, encode, to_json
from schemas.keys import parse_key
from schemas.messages import Message as Payload
from services.dataio.errors import BadFile, binary_file, keep_what_was_read, refuse_truncated
from services.dataio.mcap_records import OnCut, exception_text, records, starts_as_mcap

if TYPE_CHECKING:
    from foxglove.messages import FrameTransforms, SceneUpdate

MESSAGE_ENCODING = JSON_ENCODING
LEGACY_ENCODING = "msgpack"  # the payloads exactly as received: recordings made before JSON
RAW_ENCODING = "application/octet-stream"  # bytes that did not decode, kept as they came
RAW_PREFIX = "raw/"
FOXGLOVE_ENCODING = "protobuf"  # the 3D scene's channels (Foxglove's well-known types), not our streams
SCHEMA_ENCODING = "jsonschema"

M = TypeVar("M", bound=BaseModel)


@dataclass(frozen=True)
class RecordedMessage:
    topic: str  # the key expression it came on (a raw one's too, without the raw/ prefix)
    payload: bytes  # the msgpack bytes of the wire (a raw one: the bytes as they came)
    log_time_ns: int
    publish_time_ns: int
    schema_name: str
    message_encoding: str = MESSAGE_ENCODING
    raw: bool = False  # a payload the recorder could not decode
    index: int = field(default=0, compare=False)  # among the file's messages, 0-based
    offset: int = field(default=0, compare=False)  # byte offset of its record (or of its chunk)

    @property
    def position(self) -> str:
        """Where it is in its file, for an error: its index, channel, log time and byte offset."""
        topic = RAW_PREFIX + self.topic if self.raw else self.topic
        return _position(self.index, topic, self.log_time_ns, self.offset)


def _position(index: int, topic: str, log_time_ns: int, offset: int) -> str:
    return f"message {index} on {topic} (log time {log_time_ns} ns, byte {offset})"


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

    def _channel(self, topic: str, raw: bool = False) -> int:
        name_ = RAW_PREFIX + topic if raw else topic
        channel = self._channels.get(name_)
        if channel is not None:
            return channel
        if raw:  # no schema: the bytes did not decode
            channel = self._writer.register_channel(topic=name_, message_encoding=RAW_ENCODING, schema_id=0)
            self._channels[name_] = channel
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
        self._channels[name_] = channel
        return channel

    def _add(
        self, channel: int, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int | None
    ) -> None:
        seq = self._sequence.get(topic, 0)
        self._sequence[topic] = seq + 1
        self._writer.add_message(
            channel_id=channel,
            log_time=log_time_ns,
            data=data,
            publish_time=publish_time_ns if publish_time_ns is not None else log_time_ns,
            sequence=seq,
        )
        self.messages += 1

    def write(
        self, topic: str, message: Payload, log_time_ns: int, publish_time_ns: int | None = None
    ) -> None:
        """``message`` (one that came on ``topic``) as its JSON."""
        self._add(self._channel(topic), topic, to_json(message), log_time_ns, publish_time_ns)

    def write_raw(
        self, topic: str, payload: bytes, log_time_ns: int, publish_time_ns: int | None = None
    ) -> None:
        """Bytes that came on ``topic`` and did not decode, as they came (channel ``raw/<topic>``)."""
        raw = RAW_PREFIX + topic
        self._add(self._channel(topic, raw=True), raw, payload, log_time_ns, publish_time_ns)

    def write_foxglove(self, topic: str, message: SceneUpdate | FrameTransforms, log_time_ns: int) -> None:
        """A Foxglove well-known message (a 3D scene, frame transforms): protobuf, with the schema
        the ``foxglove-sdk`` package gives it, so Foxglove's panels show it."""
        channel = self._channels.get(topic)
        if channel is None:
            schema_info = message.get_schema()
            schema = self._schemas.get(schema_info.name)
            if schema is None:
                schema = self._writer.register_schema(
                    name=schema_info.name, encoding=schema_info.encoding, data=schema_info.data
                )
                self._schemas[schema_info.name] = schema
            channel = self._writer.register_channel(
                topic=topic, message_encoding=FOXGLOVE_ENCODING, schema_id=schema
            )
            self._channels[topic] = channel
        self._add(channel, topic, message.encode(), log_time_ns, None)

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


def _wire(channel: Channel, data: bytes) -> bytes:
    """The msgpack bytes of a stored message (JSON re-encoded canonically, msgpack as stored); a
    JSON integer the wire cannot carry is ``too_large``."""
    if channel.message_encoding != MESSAGE_ENCODING:
        return data
    model = parse_key(channel.topic).model
    if model is None:
        raise DecodeError(Rejection.UNKNOWN_KEY, f"no stream is published on key {channel.topic}")
    message = decode_json(data, model)
    try:
        return encode(message)
    except OverflowError:  # JSON's integers have no bound; msgpack's have 64 bits
        where = _beyond_msgpack(message.__pydantic_serializer__.to_python(message))
        raise DecodeError(
            Rejection.TOO_LARGE,
            f"{where or 'an integer'}, beyond msgpack's 64 (the wire cannot carry it)",
        ) from None


MSGPACK_INT_MIN, MSGPACK_INT_MAX = -(2**63), 2**64 - 1  # msgpack's int 64 and uint 64


def _beyond_msgpack(value: object, where: str = "") -> str | None:
    """The first integer in ``value`` (a message's plain fields) msgpack cannot pack, by its path
    and size (``field seq: an integer of 100 bits``: never its digits, which may be thousands)."""
    if isinstance(value, int) and not isinstance(value, bool):
        if MSGPACK_INT_MIN <= value <= MSGPACK_INT_MAX:
            return None
        sign = "a negative" if value < 0 else "an"
        return f"field {where or '<root>'}: {sign} integer of {value.bit_length()} bits"
    if isinstance(value, dict):
        items = [(f"{where}.{k}" if where else str(k), v) for k, v in value.items()]
    elif isinstance(value, list | tuple):
        items = [(f"{where}[{i}]", v) for i, v in enumerate(value)]
    else:
        return None
    return next((found for path, v in items if (found := _beyond_msgpack(v, path)) is not None), None)


OnBad = Callable[[BadFile], None]  # told of a stored message that does not decode, then read on


def refuse_bad(bad: BadFile) -> NoReturn:
    """A stored message that does not decode stops the reading (every reader but the bag export)."""
    raise bad


def read_messages(
    path: Path | str,
    topics: tuple[str, ...] | None = None,
    *,
    raw: bool = False,
    on_cut: OnCut = keep_what_was_read,
    on_bad: OnBad = refuse_bad,
) -> Iterator[RecordedMessage]:
    """Messages in file (= arrival) order, each with the msgpack bytes of the wire; ``raw``: the
    payloads kept raw too (flagged). A file that stops before its end (a writer killed, a file
    still being written) yields what it holds, then ``on_cut`` is told where it stops
    (``refuse_truncated``: a ``Truncated`` is raised). A file that is not MCAP or a record that
    does not parse is a ``BadFile`` naming its position; so is a stored message that does not
    decode, handed to ``on_bad`` (``refuse_bad``: raised; one that returns: that message is left
    out and the reading goes on)."""
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    index = -1
    with binary_file(path) as f:
        for offset, record in records(path, f, on_cut):
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message):
                index += 1
                channel = channels.get(record.channel_id)
                if channel is None:
                    where = _position(index, f"channel {record.channel_id}", record.log_time, offset)
                    raise BadFile(path, where, "no channel record declares its channel before it")
                if channel.message_encoding == FOXGLOVE_ENCODING:
                    continue  # the 3D scene drawn from the streams (read it with mcap or Foxglove)
                is_raw = channel.message_encoding == RAW_ENCODING
                topic = channel.topic.removeprefix(RAW_PREFIX) if is_raw else channel.topic
                if (is_raw and not raw) or (topics is not None and topic not in topics):
                    continue
                schema = schemas.get(channel.schema_id)
                bad: BadFile | None = None
                try:
                    payload = record.data if is_raw else _wire(channel, record.data)
                except DecodeError as err:
                    bad = BadFile(path, _position(index, channel.topic, record.log_time, offset), str(err))
                if bad is not None:  # raised here, not in the except: no DecodeError chained to it
                    on_bad(bad)
                    continue
                yield RecordedMessage(
                    topic=topic,
                    payload=payload,
                    log_time_ns=record.log_time,
                    publish_time_ns=record.publish_time,
                    schema_name=schema.name if schema else "",
                    message_encoding=channel.message_encoding,
                    raw=is_raw,
                    index=index,
                    offset=offset,
                )


def decode_recorded(path: Path | str, message: RecordedMessage, model: type[M]) -> M:
    """A recorded message as ``model``; one that does not decode is a ``BadFile`` naming its position."""
    try:
        return decode(message.payload, model)
    except DecodeError as err:
        raise BadFile(path, message.position, str(err)) from None


def stream_messages(
    path: Path | str, on_cut: OnCut = keep_what_was_read
) -> Iterator[tuple[RecordedMessage, Payload]]:
    """Every stream message of a recording, decoded, with its record (status replies and other
    non-stream keys left out)."""
    for m in read_messages(path, on_cut=on_cut):
        model = parse_key(m.topic).model
        if model is not None and issubclass(model, Payload):
            yield m, decode_recorded(path, m, model)


def channel_topics(path: Path | str, on_cut: OnCut = keep_what_was_read) -> Iterator[str]:
    """The topics of a file's channels as they are declared, nothing decoded (a cheap look at what
    a file holds: one pass over its records at most)."""
    with binary_file(path) as f:
        for _, record in records(path, f, on_cut):
            if isinstance(record, Channel):
                yield record.topic


def read_metadata(path: Path | str) -> dict[str, dict[str, str]]:
    """The metadata records, from the file's summary: one whose summary does not read is a ``BadFile``."""
    with binary_file(path) as f:
        starts_as_mcap(path, f, refuse_truncated)
        try:
            return {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}
        except Exception as exc:  # the mcap library raises several unrelated types
            summary = BadFile(path, None, f"its summary section does not read ({exception_text(exc)})")
        f.seek(0)
        for _ in records(path, f, refuse_truncated):  # most often the file is cut short: say where
            pass
        raise summary


def describe(path: Path | str, on_cut: OnCut = keep_what_was_read) -> dict[str, Any]:
    """Message counts and encodings per channel; every message is decoded (a bad one: ``BadFile``)."""
    counts: dict[str, int] = {}
    encodings: dict[str, str] = {}
    for m in read_messages(path, raw=True, on_cut=on_cut):
        model = parse_key(m.topic).model
        if m.message_encoding == LEGACY_ENCODING and model is not None:
            decode_recorded(path, m, model)  # a JSON one was decoded to be read
        topic = RAW_PREFIX + m.topic if m.raw else m.topic
        counts[topic] = counts.get(topic, 0) + 1
        encodings[topic] = m.message_encoding
    return {"path": str(path), "channels": counts, "encodings": encodings}


def convert(source: Path | str, target: Path | str) -> int:
    """A recording rewritten with JSON messages (as the recorder writes them now): the same
    topics, times, order and metadata; payloads kept raw stay raw. Returns the messages written."""
    source, target = Path(source), Path(target)
    if source.resolve() == target.resolve():
        raise ValueError(f"{source}: write the converted file elsewhere, then move it")
    metadata = read_metadata(source)  # before the target is made: a file that is not MCAP makes none
    recording = McapRecording(target)
    try:
        for name, data in metadata.items():
            recording.add_metadata(name, data)
        for m in read_messages(source, raw=True, on_cut=refuse_truncated):
            if m.raw:
                recording.write_raw(m.topic, m.payload, m.log_time_ns, m.publish_time_ns)
                continue
            model = parse_key(m.topic).model
            if model is None:
                raise BadFile(source, m.position, f"no stream is published on key {m.topic}")
            message = decode_recorded(source, m, model)
            assert isinstance(message, Payload)  # every stream's model is a Message
            recording.write(m.topic, message, m.log_time_ns, m.publish_time_ns)
    except BaseException:
        recording.close()
        target.unlink(missing_ok=True)  # half a recording is not its conversion
        raise
    recording.close()
    return recording.messages
