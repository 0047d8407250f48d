"""Hostile payloads are cheap to refuse (issue 13), measured on the real pipeline.

The default profile (router, predictor, selector, executor, recorder, the bridge replaying a real
session at 34 Hz). Onto ``hri/cell0/tracker/frame``, one at a time from a peer of its own: a 9 MB
map of 1M keys, a 1M-element array, a 1M-deep nesting, 16 MiB just under the router's cap, small
amplifiers under a frame's 64 KiB and headers that lie about their length (all refused by the
services, counted ``too_large`` or ``undecodable``), and 64 MB of bin or str, plain and handed
over as shared memory (dropped by the router: the sender's link and everyone else's stay up).
Measured, printed and asserted: the predictor's status answers within 1 s of each put, its RSS
grows by at most 50 MB, each refusal is counted with its reason, costs the refusing service at
most 50 ms, and the selector's decisions keep their 34 Hz with no gap over 200 ms.
"""

from __future__ import annotations

import itertools
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import msgpack
import pytest
import zenoh

from schemas import keys
from schemas.codec import DecodeError, check_size, decode
from schemas.messages import ServiceStatus, TargetDecision, TrackerFrame
from services.dataio.sessions import SESSIONS_DIR
from services.runtime.session import load_config
from services.stack import Stack
from tests.conftest import processes, wait_until
from tests.faults.helpers import FRAME_S, Watcher

pytestmark = pytest.mark.faults
CELL = "cell0"
KEY = keys.TRACKER_FRAME.key(CELL)
SESSION = SESSIONS_DIR / "real" / "kinesis-cc25.mcap"
MB = 1_000_000
MIB = 1 << 20
ROUTER_CAP = 16 * MIB + 64 * 1024  # deploy/zenoh/router.json5 transport.link.rx.max_message_size
DROPPED = "dropped by the router"
SPACING_S = 0.3


@dataclass(frozen=True)
class Hostile:
    name: str
    payload: bytes
    reason: str  # what the predictor counts, or DROPPED
    shm: bool = False  # handed over as a shared-memory segment if the link allows it


def hostile_payloads() -> list[Hostile]:
    million = msgpack.packb({f"{k:07d}": 0 for k in range(1_000_000)})
    return [
        Hostile("1M-key map", million, "too_large"),
        Hostile("1M-element array", msgpack.packb([0] * 1_000_000), "too_large"),
        Hostile("1M-deep nested array", b"\x91" * 1_000_000 + b"\x00", "too_large"),
        Hostile("16 MiB bin, under the router's cap", msgpack.packb({"cell": bytes(16 * MIB)}), "too_large"),
        Hostile("60 KB array of 60 000 items", msgpack.packb({"hand": [0] * 60_000}), "too_large"),
        Hostile("60 000-deep nesting in 60 KB", b"\x91" * 60_000 + b"\x00", "too_large"),
        Hostile("5-byte array header claiming 4G items", b"\xdd\xff\xff\xff\xff", "too_large"),
        Hostile("str header claiming 4 GB", b"\x81\xa1a\xdb\xff\xff\xff\xff", "undecodable"),
        Hostile("64 MB bin in a map", msgpack.packb({"session": bytes(64 * MB)}), DROPPED),
        Hostile("64 MB str in a map", msgpack.packb({"session": "x" * (64 * MB)}), DROPPED),
        Hostile("64 MB bin as shared memory", msgpack.packb({"session": bytes(64 * MB)}), DROPPED, shm=True),
    ]  # fmt: skip


def rss_mb(pid: int) -> float:
    """VmRSS of ``pid`` in MB (0 once it has exited)."""
    with open(f"/proc/{pid}/status") as status:
        line = next((x for x in status if x.startswith("VmRSS:")), "VmRSS: 0 kB")
    return int(line.split()[1]) / 1024


@dataclass
class RssPeak:
    """The highest VmRSS of some processes, sampled every 5 ms on a thread of its own."""

    pids: dict[str, int]
    peak: dict[str, float] = field(default_factory=dict)
    _stop: threading.Event = field(default_factory=threading.Event)

    def __post_init__(self) -> None:
        self.base = {name: rss_mb(pid) for name, pid in self.pids.items()}
        self.peak = dict(self.base)
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(0.005):
            for name, pid in self.pids.items():
                self.peak[name] = max(self.peak[name], rss_mb(pid))

    def stop(self) -> dict[str, float]:
        self._stop.set()
        self._thread.join(2)
        return {name: self.peak[name] - self.base[name] for name in self.pids}


def hostile_session(endpoint: str, shm: bool) -> zenoh.Session:
    """A peer of the router's, as anyone may start one: the client profile, or with its own big
    shared-memory pool (a local peer may then hand over a payload of any size as a segment)."""
    config = load_config("client", [endpoint])
    if shm:
        config.insert_json5("transport/shared_memory/enabled", "true")
        config.insert_json5("transport/shared_memory/transport_optimization/pool_size", str(256 * MIB))
    return zenoh.open(config)


def timed_status(session: zenoh.Session, service: str) -> tuple[ServiceStatus, float]:
    started = time.perf_counter()
    for reply in session.get(keys.status_key(CELL, service), timeout=5.0):
        if reply.ok is not None:
            return decode(reply.ok.payload.to_bytes(), ServiceStatus), time.perf_counter() - started
    raise AssertionError(f"no status from {service}")


def refusal_s(watch: Watcher, payload: bytes) -> float:
    """The node's refusal path in this process, as a service takes it (the length check, the
    decode where the length passes, the counting and the once-per-burst log): its cost, the CPU
    time of this thread, which another process busy on the machine (a second test) does not add to."""
    started = time.thread_time()
    try:
        check_size(len(payload), TrackerFrame)
        decode(payload, TrackerFrame)
    except DecodeError as err:
        watch.node.reject(KEY, err)
    return time.thread_time() - started


def test_hostile_payloads_are_cheap_to_refuse(tmp_path: Path, endpoint: str) -> None:
    payloads = hostile_payloads()
    with processes(tmp_path) as procs:
        procs.start_pipeline(endpoint, tmp_path / "run.mcap")
        watch = Watcher(endpoint)
        try:
            wait_until(
                lambda: {"predictor", "selector", "executor", "recorder"} <= watch.alive(), 90, "services"
            )
            sessions = {shm: hostile_session(endpoint, shm) for shm in (False, True)}  # the router is up
            try:
                run(procs, watch, sessions, endpoint, payloads)
            finally:
                for session in sessions.values():
                    session.close()
        finally:
            watch.close()


def run(
    procs: Stack, watch: Watcher, sessions: dict[bool, zenoh.Session], endpoint: str, payloads: list[Hostile]
) -> None:
    w = watch
    procs.start("bridge", "tracker_bridge", "--connect", endpoint, "--pacing", "realtime", "--loop",
                "--sessions", str(SESSION))  # fmt: skip
    wait_until(lambda: len(w.decisions) >= 2 * 34, 60, "2 s of decisions")
    query = w.node.session
    before, _ = timed_status(query, "predictor")
    assert not before.rejected, before.rejected
    pids = {name: procs.procs[name].pid for name in ("predictor", "selector", "recorder", "router")}
    rss = RssPeak(pids)
    started = time.time()
    try:
        counted = dict(before.rejected)
        puts = []
        for hostile in payloads:
            puts.append((time.time(), put_one(w, sessions[hostile.shm], hostile, counted)))
            time.sleep(SPACING_S)  # each payload's effect on the decisions apart from the next's
    finally:
        growth = rss.stop()
    ended = time.time()
    final, _ = timed_status(query, "predictor")
    by_key = final.rejected_by_key[KEY]
    assert by_key.get("too_large", 0) == sum(h.reason == "too_large" for h in payloads), by_key
    assert by_key.get("undecodable", 0) == sum(h.reason in ("undecodable", DROPPED) for h in payloads), by_key

    # the selector decided every frame, at 34 Hz, on its own publication clock, around the puts
    window = (started - 2.0, ended + 2.0)
    wait_until(lambda: any(s.at > window[1] + 0.5 for s in list(w.decisions)), 30, "decisions after the puts")
    decisions: list[TargetDecision] = [s.message for s in list(w.decisions)]  # type: ignore[misc]
    decisions = [d for d in decisions if d.strategy != "fuzz" and window[0] <= d.pub_wall <= window[1]]
    seqs = [d.frame_seq for d in decisions]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs))), "one decision per frame"
    published = [d.pub_wall for d in decisions]
    rate = (len(published) - 1) / (published[-1] - published[0])
    gaps = list(zip(published[1:], (b - a for a, b in itertools.pairwise(published)), strict=True))
    worst = max(gap for _, gap in gaps)
    hands = [s.message for s in list(w.hands) if started <= s.at <= ended]
    lag = sorted(h.pub_wall - h.frame_wall for h in hands)  # type: ignore[attr-defined]

    def gap_after(at: float) -> float:
        return max((gap for end, gap in gaps if at < end <= at + SPACING_S + 0.5), default=0.0)

    print("\n" + "\n".join(f"{line}; longest gap after it {gap_after(at) * 1e3:.0f} ms" for at, line in puts))
    print(
        f"RSS growth (peak - before, MB): {', '.join(f'{k} {v:.1f}' for k, v in growth.items())};"
        f" selector: {len(decisions)} decisions at {rate:.1f}/s, longest gap {worst * 1e3:.0f} ms;"
        f" predictor frame→prediction while hostile: p50 {lag[len(lag) // 2] * 1e3:.1f} ms,"
        f" max {lag[-1] * 1e3:.1f} ms; {len(payloads)} payloads in {ended - started:.1f} s"
    )
    assert growth["predictor"] <= 50 and growth["router"] <= 50, growth
    assert abs(rate - 1 / FRAME_S) < 1.5, rate
    assert worst < 0.2, worst
    for name, proc in procs.procs.items():
        assert proc.poll() is None, f"{name} died:\n{procs.log(name)[-3000:]}"
        assert "Traceback" not in procs.log(name), procs.log(name)[-3000:]


def put_one(w: Watcher, sender: zenoh.Session, hostile: Hostile, counted: dict[str, int]) -> str:
    """Put ``hostile`` and wait until the predictor counts it (a dropped one: the marker put
    after it on the same link); ``counted`` (the predictor's ``rejected``) is brought up to date.
    Returns the line of figures."""
    query = w.node.session
    put_at = time.perf_counter()
    sender.put(KEY, hostile.payload, congestion_control=zenoh.CongestionControl.BLOCK)
    put_s = time.perf_counter() - put_at
    _, answer_s = timed_status(query, "predictor")  # while the payload arrives
    assert answer_s < 1.0, (hostile.name, answer_s)
    if hostile.reason == DROPPED:  # the link it came on is still up: what follows is taken
        sender.put(KEY, b"garbage", congestion_control=zenoh.CongestionControl.BLOCK)
    reason = "undecodable" if hostile.reason == DROPPED else hostile.reason
    counted[reason] = counted.get(reason, 0) + 1
    want = dict(counted)
    wait_until(
        lambda: timed_status(query, "predictor")[0].rejected == want,
        10,
        f"the predictor to count {hostile.name} as {want}",
        interval=0.005,
    )
    counted_s = time.perf_counter() - put_at
    in_process = refusal_s(w, hostile.payload)
    assert in_process < 0.05, (hostile.name, in_process)
    what = "the marker after it" if hostile.reason == DROPPED else "it"
    return (
        f"{hostile.name:37} {len(hostile.payload) / MB:4.1f} MB {hostile.reason:21}"
        f" put {put_s * 1e3:3.0f} ms, status in {answer_s * 1e3:4.1f} ms,"
        f" {what} counted {counted_s * 1e3:4.0f} ms after the put,"
        f" refused in process in {in_process * 1e3:.3f} ms of CPU"
    )
