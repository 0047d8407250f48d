"""MCAP recordings: what is written is read back in order, chunked or not, whole or cut short."""

from __future__ import annotations

import tracemalloc
from pathlib import Path

import pytest
from mcap.reader import make_reader

from schemas import keys
from schemas.codec import encode
from schemas.messages import TrackerFrame
from services.dataio.mcap_files import McapRecording, read_messages, read_metadata

pytestmark = pytest.mark.unit
TOPIC = keys.TRACKER_FRAME.key("cell0")


def frame(seq: int) -> TrackerFrame:
    return TrackerFrame(
        cell="cell0", seq=seq, frame_seq=seq, stamp=seq / 34, session="s", trial=0, hand=(0, 0, 0)
    )


def payload(seq: int) -> bytes:
    return encode(frame(seq))


def write(recording: McapRecording, n: int, flush: bool) -> None:
    for seq in range(n):
        recording.write(TOPIC, frame(seq), log_time_ns=1_000 + seq, publish_time_ns=900 + seq)
        if flush:
            recording.flush()


@pytest.mark.parametrize("chunked", [True, False])
def test_a_finished_recording_reads_back_in_order_with_its_metadata(tmp_path: Path, chunked: bool) -> None:
    path = tmp_path / "run.mcap"
    recording = McapRecording(path, chunked=chunked)
    recording.add_metadata("session", {"name": "s"})
    write(recording, 50, flush=not chunked)
    recording.close()
    read = list(read_messages(path))
    assert [m.payload for m in read] == [payload(k) for k in range(50)]
    assert [(m.log_time_ns, m.publish_time_ns) for m in read] == [(1_000 + k, 900 + k) for k in range(50)]
    assert {m.topic for m in read} == {TOPIC} and read[0].schema_name == TrackerFrame.schema_id()
    assert read_metadata(path) == {"session": {"name": "s"}}
    with open(path, "rb") as f:  # what Foxglove and the mcap CLI use: the indexed reader
        summary = make_reader(f).get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == 50


@pytest.mark.parametrize("chunked", [True, False])
def test_a_killed_writer_leaves_everything_it_flushed(tmp_path: Path, chunked: bool) -> None:
    path = tmp_path / "killed.mcap"
    recording = McapRecording(path, chunked=chunked)
    write(recording, 20, flush=True)
    # no close: the process was killed (the open file is left as the OS has it)
    assert [m.payload for m in read_messages(path)] == [payload(k) for k in range(20)]


def test_flushing_every_message_unchunked_keeps_memory_flat(tmp_path: Path) -> None:
    # chunked, each flush closes a chunk whose index entry is kept until the file closes
    def grown(chunked: bool, n: int) -> int:
        recording = McapRecording(tmp_path / f"m-{chunked}-{n}.mcap", chunked=chunked)
        write(recording, 200, flush=True)  # channels and schemas registered, buffers warm
        tracemalloc.start()
        before = tracemalloc.get_traced_memory()[0]
        write(recording, n, flush=True)
        after = tracemalloc.get_traced_memory()[0]
        tracemalloc.stop()
        recording.close()
        return after - before

    assert grown(chunked=True, n=3000) > 500_000  # the cost this avoids: > 150 B per message
    assert grown(chunked=False, n=3000) < 20_000
