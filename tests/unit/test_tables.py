"""Recordings as dataframes: a row per message, the fields as typed columns, parquet round trip."""

from __future__ import annotations

from pathlib import Path

import polars as pl
import pytest

from schemas import keys
from schemas.codec import decode
from schemas.messages import RobotState, TrackerFrame
from services.dataio.mcap_files import McapRecording, read_messages
from services.dataio.sessions import bundled_sessions, load_session
from services.dataio.tables import export_parquet, read_tables

pytestmark = pytest.mark.unit


def recording_with_every_kind(path: Path) -> Path:
    """A bundled session's messages, a robot state (lists, a quaternion, optionals) and a raw payload."""
    session = load_session(bundled_sessions("synthetic/*.mcap")[0])
    recording = McapRecording(path)
    for m in read_messages(session.path):
        model = keys.parse_key(m.topic).model
        assert model is not None
        recording.write(m.topic, decode(m.payload, model), m.log_time_ns)  # type: ignore[arg-type]
    state = RobotState(
        cell="cell0", seq=0, stamp=1.0, frame_seq=3, frame_wall=1.0, recv_wall=1.0, pub_wall=1.0,
        executor="ur5", joints=(0.1, 0.2, 0.3, 0.4, 0.5, 0.6), tcp_position=(1, 2, 3),
        tcp_orientation=(0, 0, 0, 1), prop_position=(1, 2, 3.5), moving=True, human_distance_m=0.4,
    )  # fmt: skip
    recording.write(keys.EXECUTOR_STATE.key("cell0"), state, 5)
    recording.write_raw(keys.TRACKER_FRAME.key("cell0"), b"\\xc1", 6)
    recording.close()
    return path


def test_every_stream_is_a_table_with_a_row_per_message_and_the_fields_as_columns(tmp_path: Path) -> None:
    path = recording_with_every_kind(tmp_path / "run.mcap")
    tables = read_tables(path)
    counts: dict[str, int] = {}
    for m in read_messages(path):
        suffix = keys.parse_key(m.topic).suffix
        counts[suffix] = counts.get(suffix, 0) + 1
    assert {s: t.height for s, t in tables.items() if s != "raw"} == counts
    frames = [
        decode(m.payload, TrackerFrame) for m in read_messages(path) if m.topic.endswith("tracker/frame")
    ]
    table = tables["tracker/frame"]
    assert table.schema["hand_x"] == pl.Float64 and table.schema["seq"] == pl.Int64
    assert table.select("hand_x", "hand_y", "hand_z").rows() == [f.hand for f in frames]
    assert table["stamp"].to_list() == [f.stamp for f in frames] and table["seq"].to_list() == [
        f.seq for f in frames
    ]
    state = tables["executor/state"].row(0, named=True)
    assert state["joints"] == [0.1, 0.2, 0.3, 0.4, 0.5, 0.6] and state["joint_velocities"] is None
    assert (state["tcp_orientation_x"], state["tcp_orientation_w"], state["moving"]) == (0.0, 1.0, True)
    assert tables["raw"]["payload"].to_list() == [b"\\xc1"]


def test_parquet_holds_the_same_tables(tmp_path: Path) -> None:
    path = recording_with_every_kind(tmp_path / "run.mcap")
    written = export_parquet(path, tmp_path / "tables")
    tables = read_tables(path)
    assert set(written) == set(tables) and written["tracker/frame"].name == "tracker_frame.parquet"
    for stream, file in written.items():
        assert pl.read_parquet(file).equals(tables[stream]), stream
