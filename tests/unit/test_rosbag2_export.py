"""A recording as a rosbag2 bag, read back with rosbags (``AnyReader``: the bag's own embedded
message definitions, their RIHS01 hashes checked): the same messages per topic as the recording,
message by message; a recording cut short gives what it holds, and says where it stops."""

from __future__ import annotations

from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

import pytest
import yaml
from rosbags.highlevel import AnyReader

from schemas import keys
from schemas.codec import decode
from schemas.messages import ExecutorEvent, HandPrediction, Message, RobotState, TargetDecision, TrackerFrame
from schemas.ros2 import topics
from services.dataio.errors import BadFile, Truncated
from services.dataio.mcap_files import RecordedMessage, read_messages
from services.dataio.rosbag2_export import export_rosbag2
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
