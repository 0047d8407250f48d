"""Recorder service: everything on ``hri/**`` into one MCAP per run, a summary per trial.

Payloads are written exactly as received (one channel per key expression, the model's JSON
Schema as channel schema); by default each message is flushed to the OS as it is written
(``flush_s = 0``), so a killed recorder leaves a readable file with everything it received
(a bulk replay sets ``flush_s`` to close a chunk only that often). Each trial's end publishes
a ``TrialSummary`` with the trial's metrics (``metrics.py``) on ``hri/<cell>/recorder/trial``, appends it to
``<recording>.trials.jsonl`` beside the MCAP and prints one line; SIGINT/SIGTERM prints the mean
metrics per strategy and executor mode over the trials seen.

Latency hops, from the wall clocks every derived message carries (``time.time()`` of each
process, so one clock on one machine): tracker→predictor = prediction received − frame published;
predictor→selector = decision published − prediction published (includes the decision itself);
selector→executor = decision's state received − decision published; end to end = robot state
published − frame published.

Bounded: at most ``max_cells`` cells at once (more are rejected by the node, ``cell_limit``, and
not recorded); a cell idle for ``idle_cell_s`` is forgotten with its open trial, and an open trial
with no frame for ``trial_idle_s`` is closed as expired (both counted in ``trials_expired`` in the
status, not summarised). Seq gaps and jumps are counted per key and publisher (``seqbook.py``),
totals and the most affected publishers in the status; a trial's line names its jumps if any.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

from pydantic import Field

from schemas import keys
from schemas.codec import DecodeError
from schemas.messages import Message, TrialInfo, TrialMetrics, TrialSummary
from schemas.scene import DEFAULT_SCENE, load_scene
from services.dataio.mcap_files import McapRecording
from services.recorder.core import RecorderCore, TrialBook
from services.recorder.seqbook import SeqBook
from services.runtime import Node, Received
from services.runtime.memory import return_freed_memory
from services.runtime.service import serve
from services.runtime.settings import ServiceSettings, settings_config

PER_FRAME = tuple(s.suffix for s in (keys.PREDICTOR_HAND, keys.SELECTOR_TARGET, keys.EXECUTOR_STATE))


class RecorderSettings(ServiceSettings):
    model_config = settings_config("recorder")
    cell: str = "*"
    out_dir: Path = Path("run/recordings")
    out_file: Path | None = Field(default=None, description="Exact file to write (else a timestamped one).")
    flush_s: float = Field(
        default=0.0,
        ge=0,
        description="Close a chunk at least this often; 0: write each message unchunked and"
        " flush it (a kill -9 loses nothing received; bulk replays set 1.0 for zstd chunks).",
    )
    trial_grace_s: float = Field(default=2.0, gt=0, description="Wait this long for a trial's last answers.")
    trial_idle_s: float = Field(
        default=30.0,
        gt=0,
        description="An open trial with no frame for this long is closed as expired (counted, freed).",
    )
    scene: Path = DEFAULT_SCENE


def metrics_text(m: TrialMetrics) -> str:
    def t(v: float | None) -> str:
        return "-" if v is None else f"{v:.2f}"

    e2e = m.latency.get("end_to_end")
    latency = f", end to end {e2e.p50_ms:.1f}/{e2e.p99_ms:.1f} ms p50/p99" if e2e else ""
    clearance = "-" if m.min_clearance_m is None else f"{m.min_clearance_m:.3f}"
    return (
        f"{m.strategy or '?'}/{m.executor_mode or '?'} → {m.final_point}: Td {t(m.Td)} Tr {t(m.Tr)} "
        f"Dr {m.Dr:.2f} SPd {m.SPd} SPr {m.SPr} Dh {t(m.Dh)} min clearance {clearance} m, "
        f"fallbacks {sum(m.fallbacks.values())}, deadline misses {m.deadline_misses}{latency}"
    )


METRIC_NAMES = ("Td", "Tr", "Dr", "SPd", "SPr", "Dh")


@dataclass
class _GroupTotals:
    trials: int = 0
    sums: dict[str, float] = field(default_factory=lambda: dict.fromkeys(METRIC_NAMES, 0.0))
    # the trials each metric is defined in (Td, Tr and Dh are None in a trial that never got there)
    counts: dict[str, int] = field(default_factory=lambda: dict.fromkeys(METRIC_NAMES, 0))


class RunTotals:
    """Per strategy and executor mode, each metric's sum over the trials seen (the Ctrl-C
    summary's means): a few numbers per group however long the run, not every trial's metrics."""

    def __init__(self) -> None:
        self.trials = 0
        self._groups: dict[tuple[str, str], _GroupTotals] = {}

    def add(self, m: TrialMetrics) -> None:
        self.trials += 1
        group = self._groups.setdefault((m.strategy or "?", m.executor_mode or "?"), _GroupTotals())
        group.trials += 1
        for name in METRIC_NAMES:
            value = getattr(m, name)
            if value is not None:
                group.sums[name] += value
                group.counts[name] += 1

    def summary(self) -> str:
        """Mean metrics per strategy and executor mode (printed at shutdown)."""
        lines = [f"{self.trials} trials with metrics"]
        for (strategy, mode), g in sorted(self._groups.items()):
            means = " ".join(
                f"{name} {g.sums[name] / g.counts[name]:.2f}" if g.counts[name] else f"{name} -"
                for name in METRIC_NAMES
            )
            lines.append(f"  {strategy}/{mode}: {g.trials} trials, {means}")
        return "\n".join(lines)


def trial_line(summary: TrialSummary, jumps: int = 0) -> str:
    s = summary.streams
    counts = " ".join(f"{k.split('/')[1]}={v.messages}" for k, v in s.items() if k != "tracker/trial")
    gaps = sum(v.seq_gaps for v in s.values())
    rejected = sum(summary.rejected.values())
    route = f"{summary.from_point}->{summary.to_point}" if summary.from_point is not None else "?"
    jumped = f" (seq jumps {jumps})" if jumps else ""
    line = (
        f"[{summary.cell}] {summary.session} trial {summary.trial} {route}: {summary.frames}/"
        f"{summary.frames_announced} frames, {counts}, seq gaps {gaps}{jumped}, rejected {rejected}, "
        f"{summary.duration_s:.1f} s"
    )
    return line if summary.metrics is None else f"{line}\n    {metrics_text(summary.metrics)}"


def fresh_path(path: Path) -> Path:
    """``path``, or ``<stem>-1.mcap``, ``-2`` … if it exists: a recorder restarted within the second
    it started in (supervisord restarts a crashed one at once) must not truncate the file of the
    one before, which holds everything up to its last flush."""
    candidate, n = path, 0
    while candidate.exists():
        n += 1
        candidate = path.with_name(f"{path.stem}-{n}{path.suffix}")
    return candidate


def build(node: Node, settings: RecorderSettings) -> Callable[[], None] | None:
    path = settings.out_file or fresh_path(
        settings.out_dir / f"{datetime.now(UTC):%Y%m%dT%H%M%S}-{node.cell.replace('*', 'all')}.mcap"
    )
    # flushed after every message: unchunked, so memory stays flat however long the run
    recording = McapRecording(path, chunked=settings.flush_s > 0)
    node.log.info("recording to %s", path)
    core = RecorderCore()
    seqs = SeqBook(max_keys=8 * settings.max_cells)  # a cell's streams, and room to spare
    scene = load_scene(settings.scene)
    interaction = {p.id: p.position for p in scene.interaction}
    safe_ids = frozenset(p.id for p in scene.safe)
    trials_path = path.with_name(path.name + ".trials.jsonl")
    trials_path.parent.mkdir(parents=True, exist_ok=True)
    trials_file = open(trials_path, "a", encoding="utf-8")  # closed at shutdown
    totals = RunTotals()
    last_flush = [time.monotonic()]
    next_sweep = [0.0]
    node.status_extra = lambda: {
        "recording": str(path),
        "messages_written": recording.messages,
        "open_trials": len(core.open),
        "trials_expired": core.trials_expired,
        **seqs.status(),
    }

    def on_message(message: Message, received: Received) -> None:
        recording.write(
            received.key,
            received.payload,
            round(received.recv_wall * 1e9),
            round(received.pub_wall * 1e9) if received.pub_wall is not None else None,
        )
        if settings.flush_s == 0:
            recording.flush()
        suffix = keys.parse_key(received.key).suffix
        step = seqs.add(received.key, received.publisher, message.seq, received.recv_wall)
        if isinstance(message, TrialInfo):
            core.on_trial(message, received.recv_wall)
        elif suffix != keys.RECORDER_TRIAL.suffix:
            core.on_message(
                message.cell,
                suffix,
                message.seq,
                message.frame_seq,
                message,
                step=step,
                now=received.recv_wall,
            )

    def on_reject(key: str, err: DecodeError) -> None:
        core.on_rejected(keys.parse_key(key).cell, err.reason)

    def publish(book: TrialBook) -> None:
        fields = core.summary_fields(book, keys.TRACKER_FRAME.suffix)
        cell = book.start.cell
        assert book.end is not None
        out = node.cell_publisher(keys.RECORDER_TRIAL, cell)  # forgotten with the cell when idle
        summary = TrialSummary(
            cell=cell,
            seq=out.next_seq(),
            stamp=book.end.stamp,
            frame_seq=book.end.frame_seq,
            recording=str(path),
            metrics=book.metrics(interaction, safe_ids),
            **fields,
        )
        out.put(summary)
        trials_file.write(summary.model_dump_json() + "\n")
        trials_file.flush()
        if summary.metrics is not None:
            totals.add(summary.metrics)
        print(trial_line(summary, book.jumps()), flush=True)

    def close() -> None:
        trials_file.close()
        if totals.trials:
            print(totals.summary(), flush=True)

    freed = [False]  # state let go of since the last sweep: its memory goes back once per sweep

    def forget(cell: str) -> None:  # idle for idle_cell_s: the node let it go (and logs how many)
        core.forget(cell)  # an open trial with it counts as expired
        freed[0] = True

    def expire(now: float) -> None:
        expired = core.expire_trials(now, settings.trial_idle_s)
        freed[0] = freed[0] or bool(expired)
        if expired:
            named = ", ".join(f"{b.start.cell} trial {b.start.trial}" for b in expired[:5])
            more = f" and {len(expired) - 5} more" if len(expired) > 5 else ""
            node.log.warning(
                "%d open trials expired (no frame for %.0f s): %s%s",
                len(expired),
                settings.trial_idle_s,
                named,
                more,
            )
        seqs.expire(now)

    def on_idle() -> None:
        now = time.time()
        for cell in list(core.closing):
            for book in core.due(cell, now, settings.trial_grace_s, PER_FRAME):
                publish(book)
        if time.monotonic() >= next_sweep[0]:
            next_sweep[0] = time.monotonic() + min(1.0, settings.trial_idle_s / 4)
            expire(now)
            if freed[0]:
                return_freed_memory()
                freed[0] = False
        if settings.flush_s > 0 and time.monotonic() - last_flush[0] >= settings.flush_s:  # 0: per message
            recording.flush()
            last_flush[0] = time.monotonic()

    node.on_reject = on_reject
    node.on_cell_expired(forget)
    node.subscribe_all(keys.all_streams(node.cell), on_message)  # its cell, or every cell (*)
    node.at_close(recording.close)
    node.at_close(close)
    return on_idle


def main(argv: Sequence[str] | None = None) -> None:
    serve("recorder", RecorderSettings, build, argv)


if __name__ == "__main__":
    main(sys.argv[1:])
