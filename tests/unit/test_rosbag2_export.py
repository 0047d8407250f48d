"""A recording as a rosbag2 bag, read back with rosbags (``AnyReader``: the bag's own embedded
message definitions, their RIHS01 hashes checked): the same messages per topic as the recording,
message by message; a recording cut short gives what it holds, and says where it stops."""

from __future__ import annotations

from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

import pytest
import yaml
from mcap.writer import CompressionType, Writer
from rosbags.highlevel import AnyReader
from typer.testing import CliRunner

from schemas import keys
from schemas.codec import decode, to_json
from schemas.messages import ExecutorEvent, HandPrediction, Message, RobotState, TargetDecision, TrackerFrame
from schemas.ros2 import topics
from services.cli import app
from services.dataio import rosbag2_export
from services.dataio.errors import BadFile, Truncated
from services.dataio.mcap_files import RAW_ENCODING, RAW_PREFIX, RecordedMessage, read_messages
from services.dataio.rosbag2_export import default_library, export_rosbag2
from services.dataio.trajectories import DEFAULT_LIBRARY_DIR, library_for
from services.executor.library import DEFAULT_CACHE
from tests.ros2_replay import RAW_PAYLOAD, library_file, pipeline_messages, write_recording

pytestmark = pytest.mark.unit


def bag_messages(bag: Path) -> dict[str, list[tuple[int, Any]]]:
    """Each topic's (bag timestamp, message), in order, deserialized from the bag's own definitions."""
    out: dict[str, list[tuple[int, Any]]] = defaultdict(list)
    with AnyReader([bag]) as reader:
        for connection, timestamp, raw in reader.messages():
            out[connection.topic].append((timestamp, reader.deserialize(raw, connection.msgtype)))
    return out


def recorded(path: Path) -> list[tuple[RecordedMessage, Message | None]]:
    messages: list[tuple[RecordedMessage, Message | None]] = []
    for m in read_messages(path, raw=True):
        model = keys.parse_key(m.topic).model
        message = None if m.raw or model is None else decode(m.payload, model)
        messages.append((m, message))  # type: ignore[arg-type]
    return messages


def expected_counts(messages: list[tuple[RecordedMessage, Message | None]]) -> dict[str, int]:
    n: Counter[str] = Counter()
    for m, message in messages:
        if message is None:
            n[f"/hapticflow/{topics.RAW}"] += 1
            continue
        n[topics.topic("cell0", keys.parse_key(m.topic).suffix)] += 1
        if isinstance(message, RobotState):
            n[topics.topic("cell0", topics.JOINT_STATES)] += 1
            n[topics.topic("cell0", topics.PROP_POSE)] += 1
        elif isinstance(message, ExecutorEvent) and message.event == "segment_start":
            n[topics.topic("cell0", topics.SEGMENTS)] += 1
        elif isinstance(message, TrackerFrame | TargetDecision) or (
            isinstance(message, HandPrediction) and message.valid
        ):
            n[topics.topic("cell0", topics.MARKERS)] += 1
    return dict(n)


def test_a_recording_exports_to_a_bag_with_every_message(tmp_path: Path) -> None:
    path = write_recording(tmp_path / "run.mcap", pipeline_messages())
    result = export_rosbag2(path, tmp_path / "bag", library=library_file())
    assert result.bag == tmp_path / "bag" and result.cut is None
    metadata = yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert (metadata["version"], metadata["storage_identifier"]) == (8, "mcap")
    assert metadata["custom_data"]["hapticflow.recording"] == "run.mcap"
    (file,) = metadata["relative_file_paths"]
    assert (tmp_path / "bag" / file).is_file() and file.endswith(".mcap")
    messages = recorded(path)
    expected = expected_counts(messages)
    bag = bag_messages(tmp_path / "bag")
    assert {t: len(v) for t, v in bag.items()} == expected == {t: n for t, (_, n) in result.topics.items()}
    assert metadata["message_count"] == sum(expected.values()) == result.messages
    assert {
        t["topic_metadata"]["name"]: t["message_count"] for t in metadata["topics_with_message_count"]
    } == expected
    assert result.read == len(messages) and set(result.skipped) == {"prediction_not_valid"}
    # message by message: bag time = the recorder's log time, header stamp = the publication time
    states = [(m, s) for m, s in messages if isinstance(s, RobotState)]
    joints = bag[topics.topic("cell0", topics.JOINT_STATES)]
    for (m, state), (timestamp, js) in zip(states, joints, strict=True):
        assert timestamp == m.log_time_ns and js.position.tolist() == list(state.joints or ())
        assert js.header.stamp.sec * 10**9 + js.header.stamp.nanosec == m.publish_time_ns
    frames = [(m, f) for m, f in messages if isinstance(f, TrackerFrame)]
    for (m, frame), (timestamp, msg) in zip(frames, bag[topics.topic("cell0", "tracker/frame")], strict=True):
        assert timestamp == m.log_time_ns and (msg.hand.x, msg.hand.y, msg.hand.z) == frame.hand
        assert (msg.lineage.seq, msg.lineage.session_stamp) == (frame.seq, frame.stamp)
    decisions = [d for _, d in messages if isinstance(d, TargetDecision)]
    for decision, (_, msg) in zip(decisions, bag[topics.topic("cell0", "selector/target")], strict=True):
        assert (msg.point, msg.rule, msg.wall.pub_wall) == (decision.point, decision.rule, decision.pub_wall)
    starts = [e for _, e in messages if isinstance(e, ExecutorEvent) and e.event == "segment_start"]
    segments = bag[topics.topic("cell0", topics.SEGMENTS)]
    assert [len(t.points) for _, t in segments] and len(segments) == len(starts) >= 2
    ((_, raw),) = bag["/hapticflow/raw"]
    assert (raw.key, raw.data.tobytes()) == (keys.TRACKER_FRAME.key("cell0"), RAW_PAYLOAD)
    lines = result.lines()
    assert lines[-1].startswith(f"{tmp_path / 'bag'}: rosbag2 (mcap, version 8, ros2_humble types")
    assert f"{result.messages} messages on {len(expected)} topics" in lines[-1]
    assert "not in the bag: prediction_not_valid" in lines[-1]
    with pytest.raises(FileExistsError):
        export_rosbag2(path, tmp_path / "bag")


def test_a_recording_cut_short_exports_what_it_holds_and_says_where_it_stops(tmp_path: Path) -> None:
    whole = write_recording(tmp_path / "run.mcap", pipeline_messages())
    data = whole.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    cuts: list[Truncated] = []
    result = export_rosbag2(cut, tmp_path / "bag", on_cut=cuts.append)
    assert result.cut is not None and cuts == [result.cut] and result.cut.messages == result.read > 100
    held = recorded(cut)
    assert len(held) == result.read < len(recorded(whole))
    expected = expected_counts(held)
    expected.pop(topics.topic("cell0", topics.SEGMENTS), None)  # no library given: counted instead
    assert {t: len(v) for t, v in bag_messages(tmp_path / "bag").items()} == expected
    assert result.skipped["no_library"] >= 1
    # nothing valid at all: no bag; not MCAP: a BadFile, no bag either
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(data[:20])
    nothing = export_rosbag2(empty, tmp_path / "none")
    assert nothing.bag is None and nothing.cut is not None and not (tmp_path / "none").exists()
    assert nothing.lines() == ["nothing written: the recording holds no message (0 read)"]
    (tmp_path / "text.mcap").write_text("not a recording")
    with pytest.raises(BadFile, match="not an MCAP file"):
        export_rosbag2(tmp_path / "text.mcap", tmp_path / "text")
    assert not (tmp_path / "text").exists()


def with_bad_message(good: Path, path: Path, encoding: str, bad: int) -> Path:
    """``good`` rewritten on ``encoding`` channels (``json`` or the ``msgpack`` of before), its
    message ``bad`` bytes that do not decode (as tests/unit/test_hostile_files.py makes them)."""
    garbage = b"{not json" if encoding == "json" else b"\xc1 garbage"
    with open(path, "wb") as f:
        writer = Writer(f, compression=CompressionType.ZSTD)
        writer.start(profile="", library="test")
        channels: dict[str, int] = {}
        for i, m in enumerate(read_messages(good, raw=True)):
            name = RAW_PREFIX + m.topic if m.raw else m.topic
            if name not in channels:
                schema = 0 if m.raw else writer.register_schema(m.schema_name, "jsonschema", b"{}")
                channels[name] = writer.register_channel(name, RAW_ENCODING if m.raw else encoding, schema)
            payload = m.payload
            if not m.raw and encoding == "json":
                model = keys.parse_key(m.topic).model
                assert model is not None
                payload = to_json(decode(payload, model))
            writer.add_message(
                channels[name], m.log_time_ns, garbage if i == bad else payload, m.publish_time_ns
            )
        writer.finish()
    return path


@pytest.mark.parametrize("encoding", ["json", "msgpack"])
def test_an_undecodable_message_is_left_out_and_said_and_every_other_one_is_written(
    tmp_path: Path, encoding: str
) -> None:
    good = write_recording(tmp_path / "run.mcap", pipeline_messages())
    messages = recorded(good)
    bad = len(messages) // 2
    while not isinstance(messages[bad][1], TrackerFrame):  # a frame in the middle: a topic and a marker
        bad += 1
    path = with_bad_message(good, tmp_path / "bad.mcap", encoding, bad)
    result = export_rosbag2(path, tmp_path / "bag", library=library_file())
    assert result.bag == tmp_path / "bag" and result.cut is None and result.read == len(messages)
    expected = expected_counts(messages[:bad] + messages[bad + 1 :])
    assert {t: len(v) for t, v in bag_messages(tmp_path / "bag").items()} == expected
    assert {t: n for t, (_, n) in result.topics.items()} == expected
    assert result.skipped == {
        "prediction_not_valid": result.skipped["prediction_not_valid"],
        "undecodable": 1,
    }
    assert result.undecodable is not None and result.undecodable.path == path
    where = f"message {bad} on hri/cell0/tracker/frame (log time {messages[bad][0].log_time_ns} ns"
    assert str(result.undecodable.position).startswith(where)
    lines = result.lines()
    assert "not in the bag: " in lines[-2] and "undecodable 1" in lines[-2]
    assert lines[-1].startswith(f"not written: 1 undecodable message, the first {where}")
    assert lines[-1].endswith(result.undecodable.reason) and "undecodable" in result.undecodable.reason
    # the command: the bag written, then the first undecodable message's line (exit 1)
    out = CliRunner().invoke(app, ["export", str(path), "--rosbag2", str(tmp_path / "cli"), "--library",
                                   str(library_file())])  # fmt: skip
    assert out.exit_code == 1 and (tmp_path / "cli" / "metadata.yaml").is_file(), out.output
    assert lines[-1] in out.stdout and out.stderr.strip().endswith("(1 undecodable, not in the bag)")
    assert out.stderr.strip().startswith(f"hapticflow: {path}: {where}")


def test_the_default_library_is_the_recordings_speed_profiles_link_and_no_other_profiles(
    tmp_path: Path,
) -> None:
    assert DEFAULT_LIBRARY_DIR == DEFAULT_CACHE  # the executor's, named again (dataio imports no stage)
    path = write_recording(tmp_path / "run.mcap", pipeline_messages())  # its robot keeps "paper"
    iso = write_recording(tmp_path / "iso.mcap", with_profile(pipeline_messages(), "iso15066"))
    cache = tmp_path / "cache"
    cache.mkdir()
    assert default_library(path, cache) == (
        None,
        f"no segment trajectories (none for its profile 'paper'; no {cache}/trajectories-paper.npz:"
        " `hapticflow library --speed-profile NAME` links one, or give --library)",
    )
    library, line = default_library(iso, cache)
    assert library is None and line.startswith("no segment trajectories (none for its profile 'iso15066'")
    assert f"no {cache}/trajectories-iso15066.npz:" in line
    (cache / "trajectories-paper.npz").symlink_to(library_file())  # as `hapticflow library` links it
    assert default_library(path, cache) == (
        cache / "trajectories-paper.npz",
        f"segments from {cache / 'trajectories-paper.npz'} (the recording's speed profile, paper)",
    )
    library, line = default_library(iso, cache)  # no iso15066 link: not the paper's (its timing), said so
    assert library is None and line.startswith("no segment trajectories (none for its profile 'iso15066'")
    (cache / "trajectories-iso15066.npz").symlink_to(library_file())
    assert default_library(iso, cache)[0] == cache / "trajectories-iso15066.npz"
    session = tmp_path / "frames.mcap"  # no robot state: the paper profile's
    write_recording(session, tuple(p for p in pipeline_messages() if isinstance(p.message, TrackerFrame)))
    assert default_library(session, cache)[1].endswith("(the recording names no speed profile)")
    assert library_for("../secrets", cache) is None and library_for(".hidden", cache) is None
    assert default_library(tmp_path / "missing.mcap", cache)[0] == cache / "trajectories-paper.npz"


def with_profile(published: tuple[Any, ...], profile: str) -> tuple[Any, ...]:
    return tuple(
        type(p)(p.message.model_copy(update={"speed_profile": profile}), p.key, p.pub_wall)
        if isinstance(p.message, RobotState)
        else p
        for p in published
    )


def test_the_command_draws_segments_from_the_default_library_and_refuses_a_bag_folder_first(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = write_recording(tmp_path / "run.mcap", pipeline_messages())
    cache = tmp_path / "cache"
    cache.mkdir()
    monkeypatch.setattr(rosbag2_export, "DEFAULT_LIBRARY_DIR", cache)
    run = CliRunner().invoke
    out = run(app, ["export", str(path), "--rosbag2", str(tmp_path / "none")])
    assert out.exit_code == 0 and out.stdout.startswith("no segment trajectories ("), out.output
    assert topics.topic("cell0", topics.SEGMENTS) not in out.stdout and "no_library" in out.stdout
    (cache / "trajectories-paper.npz").symlink_to(library_file())
    out = run(app, ["export", str(path), "--rosbag2", str(tmp_path / "bag")])
    assert out.exit_code == 0 and out.stdout.startswith(f"segments from {cache / 'trajectories-paper.npz'}")
    segments = bag_messages(tmp_path / "bag")[topics.topic("cell0", topics.SEGMENTS)]
    assert len(segments) >= 2 and "no_library" not in out.stdout
    # both exports, the bag's folder there already: refused before any parquet file is written
    out = run(
        app, ["export", str(path), "--parquet", str(tmp_path / "tables"), "--rosbag2", str(tmp_path / "bag")]
    )
    said = " ".join(out.output.replace("│", " ").split())  # typer's box, its lines joined
    assert out.exit_code == 2 and "bag exists already" in said and not (tmp_path / "tables").exists()
