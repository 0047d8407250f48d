"""``hapticflow bench replay``: a session through the six real processes, timed.

Prints and saves the replay rate (frames per second through all five services), the per-hop
latency read from the run's recording (wall clocks of one machine) and the selector's fallbacks
by reason.
"""

from __future__ import annotations

import os
import re
import sys
import tempfile
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from schemas.codec import decode
from schemas.keys import TRACKER_FRAME, parse_key
from schemas.messages import Message, RobotState, TargetDecision, TrackerFrame, TrialInfo
from services.dataio.mcap_files import read_messages, stream_messages
from services.dataio.sessions import SESSIONS_DIR, load_session
from services.evaluation.procstat import cpu_seconds, rss_mb
from services.recorder.latency import hop_latencies, summarise
from services.stack import Stack, free_endpoint

if TYPE_CHECKING:
    from services.runtime import Node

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


def bench_latency(
    seconds: float, model: str = "egp", session: Path | None = None, scene_3d: bool = True
) -> dict[str, Any]:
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
        scene = () if scene_3d else ("--no-scene-3d",)
        stack.start("recorder", "recorder", *connect, "--out-file", str(recording), *scene)
        bridge = stack.start(
            "bridge", "tracker_bridge", *connect, "--pacing", "realtime", "--loop",
            "--sessions", str(session or default_session()),
        )  # fmt: skip
        started = time.monotonic()
        cpu_at_start = {name: cpu_seconds(proc.pid) for name, proc in stack.procs.items()}
        while time.monotonic() - started < seconds:
            if bridge.poll() is not None:
                raise RuntimeError(f"the bridge stopped:\n{stack.log('bridge')[-2000:]}")
            time.sleep(0.5)
        ran_s = time.monotonic() - started
        cpu_share: dict[str, float] = {}  # of one core over the run at 34 Hz (the bridge's start-up in it)
        for name, proc in stack.procs.items():
            first, last = cpu_at_start[name], cpu_seconds(proc.pid)
            if first is not None and last is not None:
                cpu_share[name] = round((last - first) / ran_s, 3)
        stack.stop("bridge")
        time.sleep(1.0)  # the last frames' answers reach the recorder
        recorder_cpu_s = cpu_seconds(stack.procs["recorder"].pid)
        stack.stop("recorder")
        run = read_run(recording)
        frames = run.frames
        decisions = [m for m in run.messages if isinstance(m, TargetDecision)]
        return {
            "seconds": seconds,
            "model": model,
            "frames": frames,
            "decisions": len(decisions),
            "deadline_misses": sum(
                1 for d in decisions if d.fallback_reason and "deadline" in d.fallback_reason.split("; ")
            ),
            "fallbacks": dict(Counter(d.fallback_reason for d in decisions if d.fallback)),
            "hops": run.hops(),
            # what recording costs: the recorder's CPU over the run, the file's size per minute
            "recorder_cpu_s": recorder_cpu_s,
            "cpu_share": cpu_share,
            "scene_3d": scene_3d,
            "recording_mb_per_min": recording.stat().st_size / 1e6 / (seconds / 60.0),
            "clock": "time.time() in each process, one machine: frame published (bridge), prediction "
            "received/published (predictor), decision published (selector), state received/published "
            "(executor)",
        }


@dataclass(frozen=True)
class RecordedRun:
    stored: int  # every message the recorder stored
    frames: int  # tracker frames among them
    messages: list[Message]  # the stream messages

    def hops(self) -> dict[str, dict[str, float]]:
        """Per-hop p50/p99/max (ms), from the wall clocks the messages carry."""
        table = summarise(hop_latencies(self.messages))
        return {k: {n: v[n] for n in ("p50_ms", "p99_ms", "max_ms")} for k, v in table.items()}


def read_run(recording: Path) -> RecordedRun:
    messages = [message for _, message in stream_messages(recording)]
    return RecordedRun(len(messages), sum(isinstance(m, TrackerFrame) for m in messages), messages)


def wait_alive(node: Node, cell: str, alive: set[str], timeout: float = 120.0) -> None:
    """Until the predictor, selector and executor have declared their tokens for ``cell`` (their
    start-up done: the executor's library loaded, the predictor's JIT compiled), into ``alive``."""
    node.subscribe_liveliness(
        f"hri/{cell}/alive/*", lambda k, up: alive.add(k.rsplit("/", 1)[1]) if up else None
    )
    deadline = time.monotonic() + timeout
    while not {"predictor", "selector", "executor"} <= alive:
        if time.monotonic() > deadline:
            raise TimeoutError(
                f"after {timeout:.0f} s only {sorted(alive)} of predictor, selector, executor are up"
            )
        node.poll(0.1)


SOAK_SERVICES = ("router", "predictor", "selector", "executor", "recorder", "bridge")


def percentile(values: list[float], q: float) -> float | None:
    if not values:
        return None
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, max(0, round(q / 100 * (len(ordered) - 1))))]


def _slope_per_min(points: list[tuple[float, float]]) -> float | None:
    """Least-squares slope of (seconds, MB) in MB/min."""
    if len(points) < 2:
        return None
    n = len(points)
    mt = sum(t for t, _ in points) / n
    mv = sum(v for _, v in points) / n
    den = sum((t - mt) ** 2 for t, _ in points)
    return 60.0 * sum((t - mt) * (v - mv) for t, v in points) / den if den else None


def bench_soak(
    minutes: float,
    model: str = "cgp",
    session: Path | None = None,
    sample_s: float = 10.0,
    progress: bool = True,
) -> dict[str, Any]:
    """The five processes at real time (34 Hz, looping the session) for ``minutes``, as ``make up``
    runs them. Every ``sample_s`` each process's RSS (``/proc/<pid>/status`` VmRSS) and the end to
    end latency (robot state published − frame published, from ``executor/state`` received live
    here) of the window since the previous sample; at the end memory growth per process (MB/min,
    least squares over the samples after the first, and last − first) and the p99 drift (first vs
    last window), deadline misses from the selector's decisions."""
    from schemas import keys
    from services.runtime import Node, Received, ServiceSettings

    cell = "cell0"
    with tempfile.TemporaryDirectory(prefix="hapticflow-soak-") as tmp, Stack(Path(tmp)) as stack:
        endpoint = free_endpoint()
        connect = ("--connect", endpoint)
        stack.start("router", "router", "--listen", endpoint)
        stack.start("predictor", "predictor", *connect, "--model", model)
        stack.start("selector", "selector", *connect)
        stack.start("executor", "executor", *connect, "--clock", "wall")
        stack.start("recorder", "recorder", *connect, "--out-file", str(Path(tmp) / "run.mcap"))
        node = Node("bench_soak", ServiceSettings(cell=cell, connect=[endpoint]))
        e2e: list[float] = []
        window = {"states": 0, "decisions": 0, "misses": 0, "fallbacks": 0}

        def on_state(state: RobotState, _r: Received) -> None:
            e2e.append((state.pub_wall - state.frame_wall) * 1e3)
            window["states"] += 1

        def on_decision(d: TargetDecision, _r: Received) -> None:
            window["decisions"] += 1
            window["fallbacks"] += d.fallback
            window["misses"] += bool(d.fallback_reason and "deadline" in d.fallback_reason.split("; "))

        node.subscribe(keys.EXECUTOR_STATE, on_state)
        node.subscribe(keys.SELECTOR_TARGET, on_decision)
        samples: list[dict[str, Any]] = []
        try:
            # the services are up (executor library, predictor JIT) once their tokens are
            alive: set[str] = set()
            wait_alive(node, cell, alive)
            bridge = stack.start(
                "bridge", "tracker_bridge", *connect, "--pacing", "realtime", "--loop",
                "--sessions", str(session or default_session()),
            )  # fmt: skip
            started = time.monotonic()
            next_sample = started + sample_s
            end = started + minutes * 60.0
            while True:
                node.poll(min(0.05, max(0.0, next_sample - time.monotonic())))
                if bridge.poll() is not None:
                    raise RuntimeError(f"the bridge stopped:\n{stack.log('bridge')[-2000:]}")
                now = time.monotonic()
                if now < next_sample:
                    continue
                dead = [n for n in SOAK_SERVICES if stack.procs[n].poll() is not None]
                sample: dict[str, Any] = {
                    "t_s": round(now - started, 1),
                    "rss_mb": {n: rss_mb(stack.procs[n].pid) for n in SOAK_SERVICES},
                    "e2e_p50_ms": percentile(e2e, 50),
                    "e2e_p99_ms": percentile(e2e, 99),
                    "e2e_max_ms": max(e2e) if e2e else None,
                    **window,
                    "loadavg_1min": os.getloadavg()[0],
                    "dead": dead,
                }
                samples.append(sample)
                if progress:
                    rss = " ".join(f"{n}={v:.0f}" for n, v in sample["rss_mb"].items() if v is not None)
                    print(
                        f"[soak {sample['t_s']:6.0f} s] e2e p50/p99 {sample['e2e_p50_ms'] or 0:.1f}/"
                        f"{sample['e2e_p99_ms'] or 0:.1f} ms, states {window['states']}, misses "
                        f"{window['misses']}, load {sample['loadavg_1min']:.2f}, RSS MB {rss}",
                        file=sys.stderr,
                        flush=True,
                    )
                if dead:
                    raise RuntimeError(f"processes died during the soak: {dead}")
                e2e.clear()
                window.update(states=0, decisions=0, misses=0, fallbacks=0)
                next_sample += sample_s
                if now >= end:
                    break
            stack.stop("bridge")
        finally:
            node.close()
    growth: dict[str, dict[str, float | None]] = {}
    for name in SOAK_SERVICES:
        series = [(s["t_s"], s["rss_mb"][name]) for s in samples if s["rss_mb"][name] is not None]
        steady = series[1:] if len(series) > 2 else series  # the first window still warms up
        growth[name] = {
            "first_mb": series[0][1] if series else None,
            "last_mb": series[-1][1] if series else None,
            "total_mb": series[-1][1] - series[0][1] if series else None,
            "mb_per_min": _slope_per_min(steady),
        }
    first, last = (samples[0], samples[-1]) if samples else ({}, {})
    return {
        "minutes": minutes,
        "model": model,
        "sample_s": sample_s,
        "windows": len(samples),
        "states": sum(s["states"] for s in samples),
        "decisions": sum(s["decisions"] for s in samples),
        "states_per_s": sum(s["states"] for s in samples) / (len(samples) * sample_s) if samples else 0.0,
        "deadline_misses": sum(s["misses"] for s in samples),
        "fallbacks": sum(s["fallbacks"] for s in samples),
        "memory": growth,
        "e2e_p99_first_ms": first.get("e2e_p99_ms"),
        "e2e_p99_last_ms": last.get("e2e_p99_ms"),
        "e2e_p99_drift_ms": (last["e2e_p99_ms"] - first["e2e_p99_ms"])
        if samples and first.get("e2e_p99_ms") is not None and last.get("e2e_p99_ms") is not None
        else None,
        "loadavg_1min": {
            "min": min(s["loadavg_1min"] for s in samples) if samples else None,
            "max": max(s["loadavg_1min"] for s in samples) if samples else None,
        },
        "samples": samples,
        "clock": "end to end = executor/state pub_wall − frame_wall (time.time() of the bridge and the "
        "executor, one machine), received live by the bench process",
    }
