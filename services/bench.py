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
