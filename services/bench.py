"""``hapticflow bench replay``: a session through the six real processes, timed.

Prints and saves the replay rate (frames per second through all five services), the per-hop
latency read from the run's recording (wall clocks of one machine) and the selector's fallbacks
by reason.
"""

from __future__ import annotations

import json
import re
import tempfile
import time
from collections import Counter
from pathlib import Path
from typing import Any

from schemas.codec import decode
from schemas.keys import TRACKER_FRAME, parse_key
from schemas.messages import Message, TargetDecision, TrialInfo
from services.recorder.latency import hop_latencies, summarise
from services.runtime.recording import read_messages
from services.stack import Stack, free_endpoint
from services.tracker_bridge.sessions import SESSIONS_DIR, load_session

DONE = re.compile(r"done: (\d+) frames in ([\d.]+) s")


def bench_replay(
    session: Path, pacing: str, inflight: int, speed: float, timeout_s: float = 600
) -> dict[str, Any]:
    with tempfile.TemporaryDirectory(prefix="hapticflow-bench-") as tmp, Stack(Path(tmp)) as stack:
        endpoint, recording = free_endpoint(), Path(tmp) / "run.mcap"
        stack.start_pipeline(endpoint, recording)
        bridge = stack.start(
            "bridge",
            "tracker_bridge",
            "--connect",
            endpoint,
            "--pacing",
            pacing,
            "--inflight",
            str(inflight),
            "--speed",
            str(speed),
            "--sessions",
            str(session),
        )
        if bridge.wait(timeout_s) != 0:
            raise RuntimeError(f"the bridge failed:\n{stack.log('bridge')[-2000:]}")
        # the recorder prints a trial's line once every stream has answered the trial's last frame
        trials = sum(
            isinstance(e.message, TrialInfo) and e.message.phase == "end"
            for e in load_session(session).events
        )
        deadline = time.monotonic() + 30
        while stack.log("recorder").count(" trial ") < trials and time.monotonic() < deadline:
            time.sleep(0.05)
        stack.stop("recorder")
        done = DONE.search(stack.log("bridge"))
        if done is None:
            raise RuntimeError(f"no summary in the bridge log:\n{stack.log('bridge')[-2000:]}")
        frames, seconds = int(done.group(1)), float(done.group(2))
        messages: list[Message] = []
        frame_key = TRACKER_FRAME.key("cell0")
        recorded_frames = 0
        for m in read_messages(recording):
            model = parse_key(m.topic).model
            if m.topic == frame_key:
                recorded_frames += 1
            elif model is not None and issubclass(model, Message):
                messages.append(decode(m.payload, model))
        return {
            "session": str(session),
            "pacing": pacing,
            "inflight": inflight,
            "speed": speed,
            "frames": frames,
            "frames_recorded": recorded_frames,
            "seconds": seconds,
            "frames_per_s": frames / seconds if seconds else 0.0,
            "hops": summarise(hop_latencies(messages)),
            "selector_fallbacks": dict(
                Counter(m.fallback_reason for m in messages if isinstance(m, TargetDecision) and m.fallback)
            ),
        }


def default_session() -> Path:
    return SESSIONS_DIR / "real" / "kinesis-cc25.mcap"


def write_json(result: dict[str, Any], path: Path | None) -> str:
    text = json.dumps(result, indent=2)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text + "\n")
    return text


def bench_latency(seconds: float, model: str = "egp", session: Path | None = None) -> dict[str, Any]:
    """The five processes at real time (34 Hz, looping the session) for ``seconds``: per-hop and
    end-to-end latency from the recording, deadline misses from the selector's decisions. The
    services run as ``make up`` runs them (executor on the wall clock, selector deadline 20 ms),
    the predictor with ``model``."""
    with tempfile.TemporaryDirectory(prefix="hapticflow-latency-") as tmp, Stack(Path(tmp)) as stack:
        endpoint, recording = free_endpoint(), Path(tmp) / "run.mcap"
        connect = ("--connect", endpoint)
        stack.start("router", "router", "--listen", endpoint)
        stack.start("predictor", "predictor", *connect, "--model", model)
        stack.start("selector", "selector", *connect)
        stack.start("executor", "executor", *connect, "--clock", "wall")
        stack.start("recorder", "recorder", *connect, "--out-file", str(recording))
        bridge = stack.start(
            "bridge", "tracker_bridge", *connect, "--pacing", "realtime", "--loop",
            "--sessions", str(session or default_session()),
        )  # fmt: skip
        started = time.monotonic()
        while time.monotonic() - started < seconds:
            if bridge.poll() is not None:
                raise RuntimeError(f"the bridge stopped:\n{stack.log('bridge')[-2000:]}")
            time.sleep(0.5)
        stack.stop("bridge")
        time.sleep(1.0)  # the last frames' answers reach the recorder
        stack.stop("recorder")
        messages: list[Message] = []
        frames = 0
        for m in read_messages(recording):
            parsed = parse_key(m.topic)
            if parsed.suffix == TRACKER_FRAME.suffix:
                frames += 1
            elif parsed.model is not None and issubclass(parsed.model, Message):
                messages.append(decode(m.payload, parsed.model))
        decisions = [m for m in messages if isinstance(m, TargetDecision)]
        hops = summarise(hop_latencies(messages))
        return {
            "seconds": seconds,
            "model": model,
            "frames": frames,
            "decisions": len(decisions),
            "deadline_misses": sum(
                1 for d in decisions if d.fallback_reason and "deadline" in d.fallback_reason.split("; ")
            ),
            "fallbacks": dict(Counter(d.fallback_reason for d in decisions if d.fallback)),
            "hops": {k: {n: v[n] for n in ("p50_ms", "p99_ms", "max_ms")} for k, v in hops.items()},
            "clock": "time.time() in each process, one machine: frame published (bridge), prediction "
            "received/published (predictor), decision published (selector), state received/published "
            "(executor)",
        }
