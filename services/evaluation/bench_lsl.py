"""``hapticflow bench lsl``: a session played out over LSL into the real processes (``--source lsl``).

The five services run as ``make up`` runs them (the executor on the wall clock) with the bridge
reading LSL streams; the session goes out through real liblsl outlets (``lsl_replay.play``, or a
command given, such as ``hapticflow lsl-replay``). Reported: what the recorder saw (every trial,
its frames, their rate), the latency from the outlet to the frame on the bus (LSL's timestamps and
the subscriber's receive time are one machine's ``time.monotonic`` clock), and the decisions
compared frame by frame with the services' cores replaying the same session in one process
(``inprocess.session_messages``: each trial from a robot at rest). Beside them the ros2 adapter:
every payload it puts is decoded by rosbags as its topic's type, and the recording is exported as
a rosbag2 bag and read back by rosbags, its messages per topic against the recording's.
"""

from __future__ import annotations

import json
import os
import subprocess
import tempfile
import time
import uuid
from collections import Counter, defaultdict
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from schemas import keys
from schemas.codec import decode
from schemas.lsl import stream_name
from schemas.messages import Message, TargetDecision, TrackerFrame, TrialInfo, TrialSummary
from schemas.ros2 import topics
from schemas.ros2.typestore import from_cdr
from schemas.timing import FRAME_RATE_HZ
from services.dataio.lsl_rate import at_session_rate, check_rate
from services.dataio.lsl_replay import play
from services.dataio.mcap_files import stream_messages
from services.dataio.rosbag2_export import export_rosbag2
from services.dataio.sessions import load_session
from services.evaluation.bench_live import percentile
from services.evaluation.chain import ServiceArgs
from services.evaluation.inprocess import session_messages
from services.executor.library import DEFAULT_CACHE
from services.runtime import open_session
from services.stack import Stack, free_endpoint

LIBRARY = DEFAULT_CACHE / "trajectories-paper.npz"  # `hapticflow library` links the paper profile's
Player = Callable[[Path, str], None]  # plays a session out on LSL streams named by the prefix


def play_in_process(split: bool = False, rate_hz: float = FRAME_RATE_HZ) -> Player:
    """A player that plays the session out from this process (``lsl_replay.play``)."""

    def player(session: Path, prefix: str) -> None:
        play(session, prefix=prefix, split=split, wait_s=60.0, say=lambda _line: None, rate_hz=rate_hz)

    return player


def play_with_command(command: list[str]) -> Player:
    """A player that runs ``command SESSION --prefix PREFIX`` (``hapticflow lsl-replay``)."""

    def player(session: Path, prefix: str) -> None:
        subprocess.run([*command, str(session), "--prefix", prefix], check=True, timeout=900)

    return player


def decisions_by_trial(messages: Iterable[Message]) -> dict[int, list[int]]:
    """Each trial's decided points in frame order (the frames between its start and its end)."""
    spans: dict[int, tuple[int, int]] = {}
    starts: dict[int, int] = {}
    decisions: list[TargetDecision] = []
    for m in messages:
        if isinstance(m, TrialInfo):
            if m.phase == "start":
                starts[m.trial] = m.frame_seq
            elif m.trial in starts:
                spans[m.trial] = (starts.pop(m.trial), m.frame_seq)
        elif isinstance(m, TargetDecision):
            decisions.append(m)
    out: dict[int, list[int]] = defaultdict(list)
    for trial, (first, last) in spans.items():
        out[trial] = [
            d.point for d in sorted(decisions, key=lambda d: d.frame_seq) if first <= d.frame_seq <= last
        ]
    return dict(out)


def reference_decisions(session: Path) -> dict[int, list[int]]:
    """The cores' decisions of each trial in one process: a run per trial, each numbering its
    frames from 0, so each is read on its own."""
    out: dict[int, list[int]] = {}
    run: list[Message] = []
    for m in [*session_messages(session, ServiceArgs()), None]:
        if m is None or (isinstance(m, TrialInfo) and m.phase == "start" and run):
            out |= decisions_by_trial(run)
            run = []
        if m is not None:
            run.append(m)
    return out


def agreement(live: dict[int, list[int]], reference: dict[int, list[int]]) -> dict[str, Any]:
    """How many frames' decisions agree, and whether each trial ends on the same point."""
    same = total = finals = 0
    per_trial: dict[int, dict[str, Any]] = {}
    for trial, ref in sorted(reference.items()):
        got = live.get(trial, [])
        n = min(len(got), len(ref))
        agreeing = sum(a == b for a, b in zip(got[:n], ref[:n], strict=True))
        same, total = same + agreeing, total + max(len(got), len(ref))
        final = [got[-1] if got else None, ref[-1] if ref else None]
        finals += final[0] == final[1]
        per_trial[trial] = {"frames": [len(got), len(ref)], "agreeing": agreeing, "final": final}
    return {
        "frames_agreeing": same / total if total else 0.0,
        "finals_equal": finals,
        "trials": len(per_trial),
        "per_trial": per_trial,
    }


def bench_lsl(
    session: Path,
    player: Player | None = None,
    split: bool = False,
    timeout_s: float = 120.0,
    rate_hz: float = FRAME_RATE_HZ,
) -> dict[str, Any]:
    """``split``: the bridge reads the hand, head and gaze streams ``lsl-replay --split`` sends
    (the player must send those), else the one tracker stream; ``rate_hz``, the rate they are sent
    at (a player given here must send at it)."""
    check_rate(rate_hz)  # before the processes start
    player = player or play_in_process(split, rate_hz)
    roles = ("hand", "head", "gaze") if split else ("tracker",)
    loaded = load_session(session)
    prefix = f"hapticflow-bench-{os.getpid()}-{uuid.uuid4().hex[:6]}"  # LSL is machine-wide
    with tempfile.TemporaryDirectory(prefix="hapticflow-lsl-") as tmp, Stack(Path(tmp)) as stack:
        endpoint, recording = free_endpoint(), Path(tmp) / "run.mcap"
        connect = ("--connect", endpoint)
        stack.start("router", "router", "--listen", endpoint)
        stack.start("predictor", "predictor", *connect)
        stack.start("selector", "selector", *connect)
        stack.start("executor", "executor", *connect, "--clock", "wall")
        stack.start("recorder", "recorder", *connect, "--out-file", str(recording))
        stack.start("ros2", "ros2", *connect, "--library", str(LIBRARY))
        stack.start(
            "bridge", "tracker_bridge", *connect, "--source", "lsl",
            "--lsl-streams", json.dumps([f"name={stream_name(prefix, r)}" for r in roles]),
            "--lsl-markers", f"name={stream_name(prefix, 'trials')}",
        )  # fmt: skip
        arrivals: list[float] = []  # receive − stamp of each frame, s
        with open_session("client", [endpoint]) as zsession:

            def on_frame(sample: Any) -> None:
                now = time.monotonic()
                arrivals.append(now - decode(sample.payload.to_bytes(), TrackerFrame).stamp)

            zsession.declare_subscriber(keys.TRACKER_FRAME.key(keys.DEFAULT_CELL), on_frame)
            ros_out: list[tuple[str, bytes]] = []  # what the ros2 adapter put, for a ROS side
            zsession.declare_subscriber(
                f"{topics.ROOT}/{keys.DEFAULT_CELL}/**",
                lambda sample: ros_out.append((str(sample.key_expr), sample.payload.to_bytes())),
            )
            ready = ("live source LslSource ready", "bridge"), ("publishing under", "ros2")
            _wait(lambda: all(line in stack.log(n) for line, n in ready), timeout_s, stack, "the pipeline")
            started = time.monotonic()
            player(session, prefix)
            played_s = time.monotonic() - started
            trials = len(loaded.trials)
            _wait(
                lambda: stack.log("recorder").count(" trial ") >= trials, 30, stack, "every trial's summary"
            )
            stack.stop("recorder")
        recorded = [m for _, m in stream_messages(recording)]
        bag = bag_counts(recording, Path(tmp) / "bag")
    summaries = [m for m in recorded if isinstance(m, TrialSummary)]
    reference = reference_decisions(session)
    counts = Counter(type(m).__name__ for m in recorded)
    lat_ms = [a * 1e3 for a in arrivals]
    return {
        "session": str(session),
        "streams": [stream_name("<prefix>", r) for r in roles],
        "rate_hz": rate_hz,
        "played_s": round(played_s, 2),
        "frames_in_session": len(loaded.frames),
        "frames_recorded": counts["TrackerFrame"],
        "trials_in_session": len(loaded.trials),
        "trials_recorded": [s.trial for s in summaries],
        "trial_frames": {s.trial: [s.frames, s.frames_announced] for s in summaries},
        "session_trial_frames": {
            t.trial: sum(1 for f in loaded.frames if f.trial == t.trial) for t in loaded.trials
        },
        "frame_rate_hz": {s.trial: round(s.frames / s.duration_s, 2) for s in summaries if s.duration_s > 0},
        "rejected": dict(sum((Counter(s.rejected) for s in summaries), Counter())),
        "latency_ms": {
            "p50": percentile(lat_ms, 50),
            "p99": percentile(lat_ms, 99),
            "max": max(lat_ms, default=None),
            "n": len(lat_ms),
            "what": "frame received on the bus (a Zenoh subscriber) minus its LSL timestamp: the time"
            " the outlet pushed it, on LSL's clock corrected onto the receiver's (one machine)"
            + (
                ""
                if at_session_rate(rate_hz)
                else f"; at {rate_hz:g} Hz the frame is a 34 Hz tick the bridge resampled onto, stamped"
                " with the tick: this holds the wait for the tracker's first sample at or after it"
            ),
        },
        "messages": dict(sorted(counts.items())),
        "decisions": agreement(decisions_by_trial(recorded), reference),
        "ros2_out": decoded_counts(ros_out),
        "rosbag2": bag | {"recording": dict(sorted(Counter(m_stream(m) for m in recorded).items()))},
    }


def m_stream(message: Message) -> str:
    """The stream a recorded message came on (its model's, as the bag's custom topics name it)."""
    return next(s.suffix for s in keys.STREAMS if isinstance(message, s.model))


def decoded_counts(payloads: list[tuple[str, bytes]]) -> dict[str, Any]:
    """Each payload decoded by rosbags' CDR deserializer as the type of its topic: counts per topic."""
    prefix = f"{topics.ROOT}/{keys.DEFAULT_CELL}/"
    decoded: Counter[str] = Counter()
    failed: Counter[str] = Counter()
    for key, payload in payloads:
        name = key.removeprefix(prefix)
        typename = topics.type_of(name)
        try:
            if typename is None:
                raise ValueError(f"no type for {key}")
            from_cdr(payload, typename)
            decoded[name] += 1
        except Exception:  # rosbags' error for bytes that are not the type: counted, shown
            failed[name] += 1
    return {"payloads": len(payloads), "by_topic": dict(sorted(decoded.items())), "undecodable": dict(failed)}


def bag_counts(recording: Path, out: Path) -> dict[str, Any]:
    """``recording`` exported as a rosbag2 bag and read back with rosbags: messages per topic."""
    from rosbags.rosbag2 import Reader

    export_rosbag2(recording, out, library=LIBRARY)
    with Reader(out) as reader:
        by_topic = {c.topic: c.msgcount for c in reader.connections}
    return {"messages": sum(by_topic.values()), "by_topic": dict(sorted(by_topic.items()))}


def _wait(condition: Callable[[], bool], timeout_s: float, stack: Stack, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            logs = {n: stack.log(n)[-1500:] for n in ("bridge", "recorder")}
            raise TimeoutError(f"no {what} after {timeout_s:.0f} s: {logs}")
        time.sleep(0.05)
