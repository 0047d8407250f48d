"""The live UDP source against hostile datagrams, through the real bridge process: a tracker streams
at 34 Hz while, one at a time, an attacker on loopback sends what once ended the bridge (a
5 000-digit number, 10**400, 30 000 nested brackets), what poisoned its clock (t = 1e300, t an hour
ahead), and a flood of 20 000 datagrams in 0.3 s. Each is a counted reason; the bridge never exits;
every real sample from one second after each hostile datagram is a frame (34 Hz), and the flood
is cut to the contract's rate. Prints the table the issue's note quotes: reason, frames in the
second after, the bridge's memory."""

from __future__ import annotations

import itertools
import json
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from schemas import keys
from schemas.codec import decode
from schemas.messages import ServiceStatus, TrackerFrame
from schemas.timing import FRAME_PERIOD_S, FRAME_RATE_HZ
from services.runtime import open_session
from services.tracker_bridge.live_checks import BURST_SAMPLES, MAX_RATE_HZ
from tests.conftest import free_port, processes, wait_until

pytestmark = pytest.mark.faults
CELL = "udpfuzz"
FLOOD = 20_000
FLOOD_S = 0.3
SETTLE_S = 1.0  # the bound: 34 Hz again one second after any hostile datagram
WINDOW_S = 1.0  # ... over the second that follows
FLOODED = "20 000 datagrams in 0.3 s"
PREPARE_S = 0.3  # a case's datagrams are built before the moment they are stamped for


@dataclass
class Tracker:
    """A 34 Hz tracker on its own socket and thread; t on its monotonic clock. A tracker that falls
    behind sends its current reading, not a backlog (as a real one does)."""

    port: int
    origin: float = field(default_factory=time.monotonic)
    sent: list[float] = field(default_factory=list)

    def __post_init__(self) -> None:
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def now(self) -> float:
        return round(time.monotonic() - self.origin, 6)

    def _run(self) -> None:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as udp:
            due = time.monotonic()
            while not self._stop.is_set():
                t = self.now()
                udp.sendto(json.dumps({"t": t, "hand": [0.4, 0.1, 0.9]}).encode(), ("127.0.0.1", self.port))
                self.sent.append(t)
                due = max(due + FRAME_PERIOD_S, time.monotonic())
                self._stop.wait(max(due - time.monotonic(), 0.0))

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(5)


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def _deep(n: int) -> bytes:
    return b"[" * n


def _sample(t: float, x: bytes = b"0.4") -> bytes:
    return b'{"t": %s, "hand": [%s, 0.1, 0.9]}' % (repr(t).encode(), x)


# name → (datagrams given the tracker's current t, the reason it must be counted under)
CASES: dict[str, tuple[Callable[[float], list[bytes]], str]] = {
    "a 5 000-digit number": (lambda t: [_sample(t, b"9" * 5000)], "too_large"),
    "10**400": (lambda t: [_sample(t, b"1" + b"0" * 400)], "too_large"),
    "30 000 nested [": (lambda t: [_deep(30_000)], "too_large"),
    "1 500 nested [ (under the size cap)": (lambda t: [_deep(1500)], "too_large"),
    "1e400": (lambda t: [_sample(t, b"1e400")], "non_finite"),
    "t = 1e300": (lambda t: [_sample(1e300)], "schema"),
    "t an hour ahead": (lambda t: [_sample(t + 3600.0)], "time_jump"),
    "a 60 KB datagram": (lambda t: [b" " * 60_000], "too_large"),
    "not UTF-8": (lambda t: [b"\xff\xfe\xfd"], "undecodable"),
    # plausible samples, each stamped when it is due to leave (10 ms ahead of the real stream, within
    # the clock's bound of a frame period, so not behind it): the clock takes them, the rate does not
    FLOODED: (
        lambda t: [_sample(t + 0.01 + FLOOD_S * k / FLOOD) for k in range(FLOOD)],
        "over_rate",
    ),
}


def test_no_datagram_stops_the_live_feed(tmp_path: Path, endpoint: str) -> None:
    port = free_port()
    frames: list[TrackerFrame] = []
    with processes(tmp_path) as procs:
        procs.start("router", "router", "--listen", endpoint)
        bridge = procs.start(
            "bridge", "tracker_bridge", "--connect", endpoint, "--source", "udp",
            "--udp-listen", f"127.0.0.1:{port}", "--wait-timeout-s", "0.2", "--cell", CELL,
        )  # fmt: skip
        wait_until(lambda: "live source UdpJsonSource ready" in procs.log("bridge"), 60, "the live source")
        with open_session("client", [endpoint]) as session:
            session.declare_subscriber(
                keys.TRACKER_FRAME.key(CELL),
                lambda s: frames.append(decode(s.payload.to_bytes(), TrackerFrame)),
            )
            tracker = Tracker(port)
            try:
                wait_until(lambda: len(frames) > 34, 20, "the tracker's frames")
                rows = []
                with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as attacker:
                    for name, (make, reason) in CASES.items():
                        # stamped for a moment just ahead, and sent from then: building 20 000
                        # datagrams takes tens of ms on a slow machine, which would leave the
                        # flood behind the real stream (out_of_order, not the rate's to cut)
                        at, before = tracker.now() + PREPARE_S, rss_mb(bridge.pid)
                        datagrams = make(at)
                        assert tracker.now() < at, f"{name}: building its datagrams took over {PREPARE_S} s"
                        time.sleep(max(at - tracker.now(), 0.0))
                        late = tracker.now() - at  # past the flood's 10 ms lead, it is behind the stream
                        start = time.monotonic()
                        for k, datagram in enumerate(datagrams):
                            attacker.sendto(datagram, ("127.0.0.1", port))
                            if len(datagrams) > 1 and k % 2000 == 0:  # the flood spread over FLOOD_S
                                time.sleep(max(start + FLOOD_S * k / len(datagrams) - time.monotonic(), 0))
                        sent_s = time.monotonic() - start
                        end = at + late + sent_s
                        until = end + SETTLE_S + WINDOW_S + 0.2
                        wait_until(lambda: tracker.now() > until, 10, "the window")  # noqa: B023
                        assert bridge.poll() is None, procs.log("bridge")[-3000:]
                        rows.append((name, reason, at, end, sent_s, before, rss_mb(bridge.pid), late))
            finally:
                tracker.stop()
            wait_until(lambda: frames[-1].stamp >= tracker.sent[-1], 10, "the tracker's last frame")
            [reply] = list(session.get(keys.status_key(CELL, "tracker_bridge"), timeout=5))
            assert reply.ok is not None
            status = decode(reply.ok.payload.to_bytes(), ServiceStatus)
    stamps = sorted(f.stamp for f in frames)
    published = set(stamps)
    print(
        f"\n{'case':38} {'reason':12} {'frames 1-2 s after':>18} {'sent in':>8} {'gap ms':>7} {'RSS MB':>14}"
    )
    for name, reason, at, end, sent_s, before, after, late in rows:
        real = [t for t in tracker.sent if end + SETTLE_S <= t < end + SETTLE_S + WINDOW_S]
        got = [t for t in real if t in published]
        memory = f"{before:6.1f}→{after:6.1f}"
        around = [t for t in stamps if at - 0.2 <= t <= end + SETTLE_S]  # the longest pause in the feed
        gap_ms = max((b - a for a, b in itertools.pairwise(around)), default=float("nan")) * 1e3
        print(f"{name:38} {reason:12} {len(got):>8} of {len(real):<8} {sent_s:>7.2f}s {gap_ms:7.1f} {memory}")
        assert got == real, f"{name}: {len(real) - len(got)} real samples lost after the settle"
        if name != FLOODED:  # one hostile datagram costs that datagram: no real sample at all
            lost = [t for t in tracker.sent if at <= t < end + SETTLE_S and t not in published]
            assert lost == [], f"{name}: real samples lost {lost}"
        assert len(real) >= 0.9 * FRAME_RATE_HZ * WINDOW_S, f"{name}: the tracker itself fell behind"
        assert reason in status.rejected, (
            f"{name} (sent {late * 1e3:.1f} ms after its stamps): {reason} not among {dict(status.rejected)}"
        )
        assert after - before < 20, f"{name}: the bridge grew {after - before:.1f} MB"
    # the flood became at most the contract's rate (tracker and attacker together)
    _, _, at, end, *_ = rows[-1]
    during = [t for t in stamps if at <= t <= end]
    assert len(during) <= MAX_RATE_HZ * (end - at) + BURST_SAMPLES + 1, (len(during), end - at)
    # every flood datagram is a frame, or counted: over the rate, behind the stream, or dropped by the kernel
    counted = sum(status.rejected.get(r, 0) for r in ("over_rate", "out_of_order"))
    assert counted + int(status.extra.get("kernel_drops", 0)) + len(during) >= FLOOD
    print(f"rejected {dict(status.rejected)}; {status.extra}")
