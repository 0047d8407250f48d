"""Recordings every MCAP tool decodes: JSON messages valid against their channels' JSON Schemas,
read back as the msgpack bytes of the wire; old msgpack files convert to the same bytes; payloads
that did not decode are kept raw on a channel of their own."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from schemas import keys
from schemas.codec import decode, encode, to_json
from services.dataio.mcap_files import (
    RAW_ENCODING,
    McapRecording,
    convert,
    describe,
    read_messages,
    read_metadata,
)
from services.dataio.sessions import bundled_sessions, load_session
from services.tracker_bridge.core import Replay
from tests.mcap_check import validate_with_mcap_alone

pytestmark = pytest.mark.unit


def write_legacy(path: Path, source: Path) -> list[bytes]:
    """``source`` as the recorder wrote files before JSON: msgpack payloads on msgpack channels."""
    payloads: list[bytes] = []
    with open(path, "wb") as f:
        writer = Writer(f, compression=CompressionType.ZSTD)
        writer.start(profile="", library="hapticflow")
        channels: dict[str, int] = {}
        for name, data in read_metadata(source).items():
            writer.add_metadata(name, data)
        for m in read_messages(source):
            if m.topic not in channels:
                model = keys.parse_key(m.topic).model
                assert model is not None
                name = model.schema_id()  # type: ignore[attr-defined]
                document = json.dumps(model.model_json_schema()).encode()
                schema = writer.register_schema(name, "jsonschema", document)
                channels[m.topic] = writer.register_channel(m.topic, "msgpack", schema)
            writer.add_message(channels[m.topic], m.log_time_ns, m.payload, m.publish_time_ns)
            payloads.append(m.payload)
        writer.finish()
    return payloads


def test_every_bundled_session_is_json_every_mcap_tool_decodes() -> None:
    for path in bundled_sessions():
        counts = validate_with_mcap_alone(path)
        session = load_session(path)
        assert sum(counts.values()) == len(session.events)
        assert describe(path)["encodings"] == dict.fromkeys(counts, "json")


def test_json_is_canonical_it_reads_back_as_the_msgpack_the_run_published() -> None:
    for path in bundled_sessions():
        with open(path, "rb") as f:
            stored = [message.data for _, _, message in make_reader(f).iter_messages(log_time_order=False)]
        for m, data in zip(read_messages(path), stored, strict=True):
            model = keys.parse_key(m.topic).model
            assert model is not None and encode(decode(m.payload, model)) == m.payload
            assert to_json(decode(m.payload, model)) == data  # the stored JSON is the wire's, both ways


def test_a_converted_msgpack_session_replays_the_original_bytes(tmp_path: Path) -> None:
    bundled = bundled_sessions("synthetic/*.mcap")[0]
    legacy = tmp_path / "legacy.mcap"
    original = write_legacy(legacy, bundled)
    assert {m.message_encoding for m in read_messages(legacy)} == {"msgpack"}  # old files still load
    assert [e.payload for e in load_session(legacy).events] == original
    converted = tmp_path / "converted.mcap"
    assert convert(legacy, converted) == len(original)
    assert read_metadata(converted) == read_metadata(legacy)
    validate_with_mcap_alone(converted)
    events = load_session(converted).events
    assert [e.payload for e in events] == original
    replayed = [o.payload for o in Replay("cell0").run(events)]  # what the bridge puts on the wire
    assert replayed == original
    times = [(m.log_time_ns, m.publish_time_ns) for m in read_messages(converted)]
    assert times == [(m.log_time_ns, m.publish_time_ns) for m in read_messages(legacy)]


def test_a_payload_that_did_not_decode_is_kept_raw_on_its_own_channel(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    frame = load_session(bundled_sessions()[0]).frames[0]
    key = keys.TRACKER_FRAME.key(frame.cell)
    recording = McapRecording(path)
    recording.write(key, frame, 1_000)
    recording.write_raw(key, b"\xc1garbage", 2_000)
    recording.close()
    assert [m.payload for m in read_messages(path)] == [encode(frame)]  # readers of data skip it
    kept = [m for m in read_messages(path, raw=True) if m.raw]
    assert [(m.topic, m.payload, m.log_time_ns) for m in kept] == [(key, b"\xc1garbage", 2_000)]
    with open(path, "rb") as f:
        channels = {c.topic: c.message_encoding for c in make_reader(f).get_summary().channels.values()}  # type: ignore[union-attr]
    assert channels == {key: "json", f"raw/{key}": RAW_ENCODING}
    assert describe(path)["channels"] == {key: 1, f"raw/{key}": 1}
    converted = tmp_path / "again.mcap"
    convert(path, converted)  # raw stays raw
    assert [(m.topic, m.payload, m.raw) for m in read_messages(converted, raw=True)] == [
        (key, encode(frame), False), (key, b"\xc1garbage", True),
    ]  # fmt: skip
