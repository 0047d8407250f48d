"""Recorder service: everything on ``hri/**`` into one MCAP per run, a summary per trial.

Payloads are written exactly as received (one channel per key expression, the model's JSON
Schema as channel schema) and the file is flushed every ``flush_s`` so a killed recorder leaves
a readable file up to its last chunk. Each trial's end publishes a ``TrialSummary`` on
``hri/<cell>/recorder/trial`` and prints one line.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence
from datetime import UTC, datetime
from pathlib import Path

from pydantic import Field

from schemas import keys
from schemas.codec import DecodeError
from schemas.messages import Message, TrialInfo, TrialSummary
from services.recorder.core import RecorderCore, TrialBook
from services.runtime import Node, Received
from services.runtime.recording import McapRecording
from services.runtime.service import CellPublishers, serve
from services.runtime.settings import ServiceSettings, settings_config

PER_FRAME = tuple(s.suffix for s in (keys.PREDICTOR_HAND, keys.SELECTOR_TARGET, keys.EXECUTOR_STATE))


class RecorderSettings(ServiceSettings):
    model_config = settings_config("recorder")
    cell: str = "*"
    out_dir: Path = Path("run/recordings")
    out_file: Path | None = Field(default=None, description="Exact file to write (else a timestamped one).")
    flush_s: float = Field(default=1.0, gt=0, description="Close a chunk at least this often.")
    trial_grace_s: float = Field(default=2.0, gt=0, description="Wait this long for a trial's last answers.")


def trial_line(summary: TrialSummary) -> str:
    s = summary.streams
    counts = " ".join(f"{k.split('/')[1]}={v.messages}" for k, v in s.items() if k != "tracker/trial")
    gaps = sum(v.seq_gaps for v in s.values())
    rejected = sum(summary.rejected.values())
    route = f"{summary.from_point}->{summary.to_point}" if summary.from_point is not None else "?"
    return (
        f"[{summary.cell}] {summary.session} trial {summary.trial} {route}: {summary.frames}/"
        f"{summary.frames_announced} frames, {counts}, seq gaps {gaps}, rejected {rejected}, "
        f"{summary.duration_s:.1f} s"
    )


def build(node: Node, settings: RecorderSettings) -> Callable[[], None] | None:
    path = (
        settings.out_file
        or settings.out_dir / f"{datetime.now(UTC):%Y%m%dT%H%M%S}-{node.cell.replace('*', 'all')}.mcap"
    )
    recording = McapRecording(path)
    node.log.info("recording to %s", path)
    core = RecorderCore()
    summaries = CellPublishers(node, keys.RECORDER_TRIAL)
    last_flush = [time.monotonic()]
    node.status_extra = lambda: {"recording": str(path), "messages_written": recording.messages}

    def on_message(message: Message, received: Received) -> None:
        recording.write(
            received.key,
            received.payload,
            round(received.recv_wall * 1e9),
            round(received.pub_wall * 1e9) if received.pub_wall is not None else None,
        )
        suffix = keys.parse_key(received.key).suffix
        if isinstance(message, TrialInfo):
            core.on_trial(message, received.recv_wall)
        elif suffix != keys.RECORDER_TRIAL.suffix:
            core.on_message(message.cell, suffix, message.seq, message.frame_seq)

    def on_reject(key: str, err: DecodeError) -> None:
        core.on_rejected(keys.parse_key(key).cell, err.reason)

    def publish(book: TrialBook) -> None:
        fields = core.summary_fields(book, keys.TRACKER_FRAME.suffix)
        cell = book.start.cell
        assert book.end is not None
        summary = TrialSummary(
            cell=cell,
            seq=summaries.next_seq(cell),
            stamp=book.end.stamp,
            frame_seq=book.end.frame_seq,
            recording=str(path),
            **fields,
        )
        summaries[cell].put(summary)
        print(trial_line(summary), flush=True)

    def on_idle() -> None:
        now = time.time()
        for cell in list(core.closing):
            for book in core.due(cell, now, settings.trial_grace_s, PER_FRAME):
                publish(book)
        if time.monotonic() - last_flush[0] >= settings.flush_s:
            recording.flush()
            last_flush[0] = time.monotonic()

    node.on_reject = on_reject
    node.subscribe_all(keys.all_streams(), on_message)
    node.at_close(recording.close)
    return on_idle


def main(argv: Sequence[str] | None = None) -> None:
    serve("recorder", RecorderSettings, build, argv)


if __name__ == "__main__":
    main(sys.argv[1:])
