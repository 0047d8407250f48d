"""The pipeline split over two network namespaces ("hosts"), linked through the fault relay.

Layout (names unique per run, removed in a finalizer even on failure)::

    ns hfA<id> ("robot site")            root namespace                 ns hfB<id> ("compute")
    router  tls/0.0.0.0:7447             services.tools.relay           predictor, selector
    tracker_bridge, executor  ◄─veth─► 10.N.M.1 │ 10.N.M.5 ◄─veth─►      --connect tls/10.N.M.5:7447
    (--clock wall), recorder             listen .5:7447 → .2:7447
    (--connect tls/127.0.0.1:7447)

Everything runs the secure multi-host profile as deploy/multihost/README.md makes it: a router
certificate for the address site B connects to (``make-certs.sh DIR 10.N.M.5``), this run's
credentials for the one cell (``hapticflow secure credentials --cells cell0``), each service as
its own ``<service>@cell0`` identity over TLS, the router's access control per cell.
       10.N.M.2                                                          10.N.M.6

The robot (executor) sits with the router and the recorder, as a robot cell would, so what it does
while the link is down (hold) reaches the recording; a Zenoh client publishing while its session
is down loses the message (nothing is queued), so an executor at site B would hold unseen.

Everything site B receives or sends crosses the relay (a prediction goes B → router → B, so it
crosses it twice). The relay runs in this test process (a thread), so the phases are switched by
calls: **clean** → **degraded** (20 ms each way, 5 % of chunks stalled 200 ms: TCP's way of
losing) → **settle** (1.5 s without faults: the stalled bytes drain) → **cut** (every
connection reset and new ones refused for 1 s) → **back** (no faults) → **linkdown** (site B's veth
down for 1 s with ``ip link``, then up: no reset, the kernel buffers and retransmits, everything
arrives late in a burst) → **after**.

Asserted, from the recorder's MCAP (the recorder is at site A, so it sees every frame the bridge
published, whatever happened to the link):

- in clean, degraded, settle, back and after: every recorded frame has exactly one
  ``selector/target`` with its ``frame_seq`` (fallbacks allowed — the prediction's extra round trip
  breaks the selector's 20 ms deadline in degraded — and reported);
- over the cut and the link down no frame has more than one decision; over the cut the frames
  without one are consecutive and were all published between the cut and the moment site B's
  clients were back (frames routed while B's sessions were down are not queued by Zenoh — nor
  should they be, they are stale);
- the pipeline reconnects on its own: decisions come again for frames published after the cut,
  by the same processes (none restarted; each still running at the end), the first within 3 s of
  the link's return (the generated client profiles retry from 0.25 s);
- no motion on a stale target: every gap of more than the stale timeout (0.5 s) between the
  executor's consecutive states holds the robot — a ``hold`` event in the gap no later than 0.5 s
  (session time) after the last target, and the next state (its target's) reports the arm
  at rest (joint velocities 0), its joints unchanged if it was at rest before; if that target is
  fresh by its stamp, a ``resume`` event for it. (The executor publishes a state per target only,
  so the joints during the gap are read at its two ends.)

Not asserted, printed: after the link-down the first target to come is *late* (its frame ~1-1.5 s
old): by stamps it follows the last one, so the executor goes on from the hold without a
``resume`` and acts on the burst of late targets (``late_targets``; whether the robot was moving on
them). The executor judges staleness by session stamps only, not by a target's wall age.

Per phase it prints frames, decisions, fallbacks by reason, holds and per-hop latency p50/p99.
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
import uuid
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from itertools import pairwise
from pathlib import Path

import pytest

from schemas import keys
from schemas.codec import decode
from schemas.messages import ExecutorEvent, HandPrediction, Message, RobotState, TargetDecision
from services.dataio.mcap_files import read_messages
from services.dataio.sessions import SESSIONS_DIR
from services.recorder.latency import hop_latencies, summarise
from services.stack import REPO
from services.tools.credentials import Layout, write_credentials
from services.tools.relay import Faults, Relay
from tests.conftest import wait_until

# both files draw a random 10.200-254.x subnet in the root namespace: one at a time under xdist
pytestmark = [pytest.mark.netns, pytest.mark.xdist_group("netns")]

SESSION = SESSIONS_DIR / "real" / "kinesis-cc25.mcap"
PORT = 7447
STALE_S = 0.5
CUT_S = 1.0
PHASE_S = 9.0
SETTLE_S = 1.5
IN_FLIGHT_S = 0.1  # a frame published this close before the cut may be on the wire when it falls
AFTER_S = 4.0
CELL = "cell0"
# the generated client profiles retry every 0.25 s growing to 1 s (Zenoh's default, 1 s doubling
# to 4 s, makes a 1 s cut cost 1 or 3 s by the race of its first retry with the link's return)
RECONNECT_S = 3.0  # the first decision after the cut, from the link's return (generous: 2 cores)


def secure_deployment(tmp: Path, router_address: str) -> Path:
    """The router's certificate for ``router_address`` and this run's credentials for ``CELL``."""
    certs, secrets = tmp / "certs", tmp / "secrets"
    made = subprocess.run(
        [str(REPO / "deploy" / "secure" / "make-certs.sh"), str(certs), router_address],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert made.returncode == 0, made.stderr
    layout = Layout(certs=str(certs), secrets=str(secrets), connect=f"tls/{router_address}:{PORT}",
                    listen=f"tls/0.0.0.0:{PORT}")  # fmt: skip
    write_credentials(secrets, layout, [CELL])
    return secrets


def run(*cmd: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    return subprocess.run(list(cmd), capture_output=True, text=True, check=check, timeout=20)


@dataclass
class Link:
    """Two namespaces, each joined to the root namespace by a veth pair."""

    ns_a: str
    ns_b: str
    root_a: str  # the root side's address towards A
    a: str  # site A's address
    root_b: str
    b: str
    devices: list[str] = field(default_factory=list)
    namespaces: list[str] = field(default_factory=list)

    def remove(self) -> None:
        for ns in self.namespaces:
            run("ip", "netns", "del", ns, check=False)
        for dev in self.devices:
            run("ip", "link", "del", dev, check=False)  # usually gone with its peer's namespace


def make_link() -> Link:
    tag = uuid.uuid4().hex[:6]
    n, m = random.randint(200, 254), random.randint(0, 254)
    link = Link(f"hfA{tag}", f"hfB{tag}", f"10.{n}.{m}.1", f"10.{n}.{m}.2", f"10.{n}.{m}.5", f"10.{n}.{m}.6")
    try:
        for ns, dev, root_ip, ns_ip in (
            (link.ns_a, f"hfa{tag}", link.root_a, link.a),
            (link.ns_b, f"hfb{tag}", link.root_b, link.b),
        ):
            run("ip", "netns", "add", ns)
            link.namespaces.append(ns)
            run("ip", "link", "add", dev, "type", "veth", "peer", "name", dev + "p")
            link.devices.append(dev)
            run("ip", "link", "set", dev + "p", "netns", ns)
            run("ip", "addr", "add", f"{root_ip}/30", "dev", dev)
            run("ip", "link", "set", dev, "up")
            run("ip", "netns", "exec", ns, "ip", "addr", "add", f"{ns_ip}/30", "dev", dev + "p")
            run("ip", "netns", "exec", ns, "ip", "link", "set", dev + "p", "up")
            run("ip", "netns", "exec", ns, "ip", "link", "set", "lo", "up")
    except (subprocess.CalledProcessError, OSError) as err:
        link.remove()
        detail = err.stderr.strip() if isinstance(err, subprocess.CalledProcessError) else str(err)
        pytest.skip(f"cannot set up network namespaces ({detail})")
    return link


@pytest.fixture
def link() -> Iterator[Link]:
    if os.geteuid() != 0:
        pytest.skip("network namespaces need root")
    made = make_link()
    try:
        yield made
    finally:
        made.remove()


class Sites:
    """Service processes started with ``ip netns exec``, logs in one folder."""

    def __init__(self, log_dir: Path) -> None:
        self.log_dir = log_dir
        self.procs: dict[str, subprocess.Popen[bytes]] = {}

    def start(self, ns: str, service: str, *args: str) -> None:
        with open(self.log_dir / f"{service}.log", "wb") as log:
            self.procs[service] = subprocess.Popen(
                ["ip", "netns", "exec", ns, sys.executable, "-m", "services.cli", "serve", service, *args],
                stdout=log,
                stderr=subprocess.STDOUT,
                cwd=REPO,
                env={**os.environ, "PYTHONUNBUFFERED": "1"},
            )

    def log(self, service: str) -> str:
        return (self.log_dir / f"{service}.log").read_text(errors="replace")

    def stop(self, service: str, timeout: float = 15) -> int | None:
        proc = self.procs[service]
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)  # ip netns exec execs: this is the service itself
        try:
            return proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            return None

    def stop_all(self) -> None:
        for service in reversed(list(self.procs)):
            self.stop(service)


def recorded(path: Path) -> tuple[list[tuple[int, float]], list[Message]]:
    """(frame seq, published wall time) of every recorded frame, and the derived messages."""
    frames: list[tuple[int, float]] = []
    messages: list[Message] = []
    if not path.exists():
        return frames, messages
    for m in read_messages(path):
        parsed = keys.parse_key(m.topic)
        if parsed.suffix == keys.TRACKER_FRAME.suffix:
            seq = int(decode(m.payload, keys.TRACKER_FRAME.model).seq)
            frames.append((seq, m.publish_time_ns / 1e9))
        elif (
            parsed.model is not None
            and issubclass(parsed.model, Message)
            and parsed.suffix != "tracker/trial"
        ):
            messages.append(decode(m.payload, parsed.model))
    return frames, messages


def decisions_after(path: Path, wall: float) -> int:
    _, messages = recorded(path)
    return sum(isinstance(m, TargetDecision) and m.frame_wall > wall for m in messages)


def ms(stats: dict[str, float] | None) -> str:
    return f"{stats['p50_ms']:.1f}/{stats['p99_ms']:.1f}" if stats else "-"


def test_pipeline_across_namespaces_survives_delay_stalls_and_a_cut(link: Link, tmp_path: Path) -> None:
    started = time.monotonic()
    recording = tmp_path / "run.mcap"
    secrets = secure_deployment(tmp_path, link.root_b)

    def local(service: str) -> tuple[str, ...]:
        return ("--zenoh", str(secrets / f"{service}@{CELL}.json5"), "--connect", f"tls/127.0.0.1:{PORT}")

    def remote(service: str) -> tuple[str, ...]:
        return ("--zenoh", str(secrets / f"{service}@{CELL}.json5"), "--connect", f"tls/{link.root_b}:{PORT}")

    sites = Sites(tmp_path)
    relay = Relay((link.root_b, PORT), (link.a, PORT), Faults(), seed=1)
    try:
        sites.start(link.ns_a, "router", "--zenoh", str(secrets / "router.json5"))
        relay.start()
        sites.start(link.ns_a, "recorder", *local("recorder"), "--cell", CELL, "--out-file", str(recording),
                    "--flush-s", "0.5")  # fmt: skip
        sites.start(link.ns_b, "predictor", *remote("predictor"))
        sites.start(link.ns_b, "selector", *remote("selector"))
        sites.start(link.ns_a, "executor", *local("executor"), "--clock", "wall")
        # the bridge waits for every service's liveliness token (through the relay) before replaying
        sites.start(link.ns_a, "tracker_bridge", *local("tracker_bridge"), "--pacing", "realtime",
                    "--sessions", str(SESSION))  # fmt: skip
        wait_until(lambda: decisions_after(recording, 0.0) > 0, 90, "the first decision", interval=0.25)
        phases: dict[str, tuple[float, float]] = {}
        t = time.time()
        wait_until(lambda: time.time() > t + PHASE_S, PHASE_S + 5, "the clean phase", interval=0.1)
        phases["clean"] = (t, time.time())

        relay.set_faults(delay_ms=20.0, loss_pct=5.0, stall_ms=200.0)
        t = time.time()
        wait_until(lambda: time.time() > t + PHASE_S, PHASE_S + 5, "the degraded phase", interval=0.1)
        relay.set_faults(delay_ms=0.0, loss_pct=0.0)
        phases["degraded"] = (t, time.time())
        # what the stalls still hold drains before the cut (else the cut, not the stalls, loses it)
        t = time.time()
        wait_until(lambda: time.time() > t + SETTLE_S, SETTLE_S + 5, "the settling", interval=0.1)
        cut_at = time.time()
        phases["settle"] = (t, cut_at - IN_FLIGHT_S)
        relay.cut(CUT_S)
        cut_done = time.time()  # the connections are closed (frames before may still be decided)
        wait_until(lambda: not relay.is_cut, CUT_S + 5, "the link back", interval=0.05)
        link_back = time.time()
        # reconnection: decisions for frames published after the link came back, same processes
        wait_until(lambda: decisions_after(recording, link_back) > 0, 30, "decisions after the cut", 0.1)
        _, messages = recorded(recording)
        resumed = min(
            m.frame_wall for m in messages if isinstance(m, TargetDecision) and m.frame_wall > cut_done
        )
        phases["cut"] = (cut_at, resumed)
        t = time.time()
        wait_until(lambda: time.time() > t + PHASE_S, PHASE_S + 5, "the back phase", interval=0.1)
        phases["back"] = (t, time.time())

        # the link itself down and up (no reset: the kernel buffers and retransmits, late)
        down_at = time.time()
        run("ip", "link", "set", "dev", link.devices[1], "down")
        wait_until(lambda: time.time() > down_at + CUT_S, CUT_S + 5, "the link down", interval=0.05)
        run("ip", "link", "set", "dev", link.devices[1], "up")
        up_at = time.time()
        wait_until(lambda: decisions_after(recording, up_at) > 0, 30, "decisions after the link is up", 0.1)
        phases["linkdown"] = (down_at, up_at)
        t = time.time()
        wait_until(lambda: time.time() > t + AFTER_S, AFTER_S + 5, "the last phase", interval=0.1)
        phases["after"] = (t, time.time())

        running = {name: proc.poll() is None for name, proc in sites.procs.items()}
        assert all(running.values()), f"a process stopped: {running}"
        # a decision recorded for a frame after the last phase: the phase's own are in (in order)
        end = phases["after"][1]
        wait_until(lambda: decisions_after(recording, end) > 0, 10, "the last phase's decisions", 0.1)
        sites.stop("tracker_bridge")
        assert sites.stop("recorder") == 0, sites.log("recorder")[-3000:]
    finally:
        sites.stop_all()
        relay.close()
    assert resumed - link_back < RECONNECT_S, f"reconnected {resumed - link_back:.2f} s after the link"
    print(f"\nrelay: {relay.stats.connections} connections, {relay.stats.stalls} stalls, "
          f"{relay.stats.cuts} cut; {relay.stats.events}")  # fmt: skip
    print(f"cut at {cut_at:.3f}, link back +{link_back - cut_at:.2f} s, first decision's frame "
          f"+{resumed - cut_at:.2f} s")  # fmt: skip

    frames, messages = recorded(recording)
    decisions: dict[int, list[TargetDecision]] = {}
    for m in messages:
        if isinstance(m, TargetDecision) and m.cell == CELL:
            decisions.setdefault(m.frame_seq, []).append(m)
    frame_wall = dict(frames)
    assert len(frame_wall) == len(frames), "a frame recorded twice"
    assert all(len(d) == 1 for d in decisions.values()), "a frame decided twice"

    def in_phase(wall: float, span: tuple[float, float]) -> bool:
        return span[0] <= wall < span[1]

    events = sorted((m for m in messages if isinstance(m, ExecutorEvent)), key=lambda m: m.seq)
    for name, span in phases.items():
        seqs = [s for s, w in frames if in_phase(w, span)]
        decided = [decisions[s][0] for s in seqs if s in decisions]
        phase_msgs = [m for m in messages if isinstance(m, HandPrediction | TargetDecision | RobotState)
                      and in_phase(m.frame_wall, span)]  # fmt: skip
        hops = summarise(hop_latencies(phase_msgs))
        holds = sum(e.event == "hold" and in_phase(e.pub_wall, span) for e in events)
        fallbacks = Counter(d.fallback_reason for d in decided if d.fallback)
        # robot states answering a target whose frame was older than the stale timeout on arrival
        late = [m for m in phase_msgs if isinstance(m, RobotState) and m.recv_wall - m.frame_wall > STALE_S]
        n_states = sum(isinstance(m, RobotState) for m in phase_msgs)
        print(f"{name:9s} {span[1] - span[0]:5.2f} s frames={len(seqs)} decisions={len(decided)} "
              f"states={n_states} "
              f"fallbacks={dict(fallbacks)} holds={holds} late_targets={len(late)} "
              f"(moving {sum(m.moving for m in late)}) p50/p99 ms: "
              + " ".join(f"{h}={ms(hops.get(h))}" for h in ("tracker->predictor", "predictor->selector",
                                                            "selector->executor", "end_to_end")))  # fmt: skip
        worst = sorted(
            (m for m in phase_msgs if isinstance(m, RobotState)), key=lambda m: m.frame_wall - m.pub_wall
        )
        print("          slowest end to end: " + ", ".join(
            f"{m.frame_seq} {1e3 * (m.pub_wall - m.frame_wall):.0f} ms"
            f" (recv +{1e3 * (m.recv_wall - m.frame_wall):.0f})"
            for m in worst[:3]))  # fmt: skip
        assert seqs, f"{name}: no frames"
        if name not in ("cut", "linkdown"):
            missing = [s for s in seqs if s not in decisions]
            assert not missing, f"{name}: frames without a decision: {missing[:20]}"
    # over the cut: the undecided frames are one run, published while site B was away
    lost = [s for s, w in frames if s not in decisions and w < phases["back"][1]]
    assert lost, "the cut lost no frame: was the link cut at all?"
    assert lost == list(range(lost[0], lost[-1] + 1)), f"undecided frames not consecutive: {lost}"
    cut_from, cut_to = phases["cut"]
    assert cut_from - IN_FLIGHT_S <= frame_wall[lost[0]] and frame_wall[lost[-1]] < cut_to, (
        lost, {s: frame_wall[s] - phases["cut"][0] for s in (lost[0], lost[-1])})  # fmt: skip
    print(f"cut: {len(lost)} frames undecided ({lost[0]}..{lost[-1]}, "
          f"{frame_wall[lost[-1]] - frame_wall[lost[0]]:.2f} s)")  # fmt: skip

    # no motion on a stale target
    states = sorted(
        (m for m in messages if isinstance(m, RobotState) and m.cell == CELL), key=lambda m: m.seq
    )
    hold_events = [e for e in events if e.event == "hold"]
    gaps = 0
    late_resumes: list[int] = []
    for before, after in pairwise(states):
        if after.recv_wall - before.recv_wall <= STALE_S + 0.05:
            continue
        gaps += 1
        held = [e for e in hold_events if before.pub_wall <= e.pub_wall <= after.pub_wall]
        assert held, f"no hold between targets {before.frame_seq} and {after.frame_seq}"
        assert held[0].at_stamp is not None and held[0].at_stamp <= before.stamp + STALE_S + 0.02, held[0]
        assert after.joint_velocities is not None and not any(after.joint_velocities), (
            f"{after.frame_seq} after the hold: arm moving {after.joint_velocities}")  # fmt: skip
        if before.joint_velocities is not None and not any(before.joint_velocities) and not before.moving:
            assert after.joints == before.joints, (before.joints, after.joints)
        resumed_ev = [e for e in events if e.event == "resume" and e.frame_seq == after.frame_seq]
        age = after.recv_wall - after.frame_wall
        if after.stamp - before.stamp > STALE_S:  # fresh by its stamp: the executor says it resumes
            assert resumed_ev, f"no resume event for the fresh target {after.frame_seq}"
            kind = "fresh target, resume"
        else:  # delivered late (the link buffered it): by stamps no gap, the executor goes on silently
            late_resumes.append(after.frame_seq)
            kind = f"LATE target (its frame {age:.2f} s old), no resume event"
        print(f"gap {after.recv_wall - before.recv_wall:.2f} s between targets {before.frame_seq} → "
              f"{after.frame_seq}: hold at +{held[0].at_stamp - before.stamp:.3f} s (session), "
              f"arm at rest; {kind}")  # fmt: skip
    assert gaps >= 1, "the cut should have held the robot"
    late = [m for m in states if m.recv_wall - m.frame_wall > STALE_S]
    print(f"{len(hold_events)} holds, {gaps} gaps > {STALE_S} s; resumed on a late target after "
          f"{late_resumes}; {len(late)} states answer targets whose frame was > {STALE_S} s old "
          f"({sum(m.moving for m in late)} of them moving); "
          f"test {time.monotonic() - started:.1f} s")  # fmt: skip
    for service in ("predictor", "selector", "executor", "router", "tracker_bridge", "recorder"):
        text = sites.log(service)
        at = text.find("Traceback")
        assert at < 0, f"{service} failed ({text.count('Traceback')} tracebacks):\n{text[at : at + 2500]}"
