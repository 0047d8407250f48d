"""Issue 13 item 7: 20 000 fake cells, each with a trial opened and never ended, leave the
wildcard services' memory flat once the cells have gone idle.

A recorder and a predictor serve ``*`` with ``max_cells`` 256 (default 1024) and ``idle_cell_s``
and the recorder's ``trial_idle_s`` 4 s (default 30 s), so that a round takes seconds: at most
``max_cells / idle_cell_s`` new cells a second get in, each costing a model, a publisher and
MCAP channels; the rest are refused before they are decoded. Two rounds: each publishes a ``TrialInfo``
start and one frame for 20 000 new cells, then waits until every service has forgotten them. The
cells beyond the cap are rejected (``cell_limit``); the held ones expire with their open trials.
Each process's RSS (``/proc/<pid>/status`` VmRSS) is read before, at the peak of and after each
round: after the second round it is where the first one left it (the state is freed and reused,
not kept: the review measured +130 MB on the recorder, never freed)."""

from __future__ import annotations

import time
import uuid
from functools import partial
from pathlib import Path

import pytest
import zenoh

from schemas import keys
from schemas.codec import encode
from schemas.messages import ServiceStatus, TrackerFrame, TrialInfo
from services.stack import Stack
from tests.conftest import processes, wait_until
from tests.faults.helpers import Watcher

pytestmark = pytest.mark.faults
CELLS = 20_000
MAX_CELLS = 256
IDLE_S = 4.0
SERVICES = ("recorder", "predictor")
SHORT = ("--idle-cell-s", str(IDLE_S), "--max-cells", str(MAX_CELLS))
BATCH = 4000  # messages (2000 cells) per burst


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise AssertionError(f"no VmRSS for {pid}")


def flood_payloads(tag: str) -> list[tuple[str, bytes]]:
    """A trial start and one frame for each of CELLS new cells."""
    out = []
    for k in range(CELLS):
        cell = f"f{tag}{k}"
        start = TrialInfo(cell=cell, seq=0, stamp=0.0, frame_seq=0, phase="start", session="flood", trial=0)
        frame = TrackerFrame(
            cell=cell, seq=0, frame_seq=0, stamp=0.0, session="flood", trial=0, hand=(0.1, 0.2, 0.3)
        )
        out += [(keys.TRACKER_TRIAL.key(cell), encode(start)), (keys.TRACKER_FRAME.key(cell), encode(frame))]
    return out


def flood(watch: Watcher, payloads: list[tuple[str, bytes]]) -> None:
    """Plain puts, as anyone may send them; blocking, so none is dropped on the way."""
    session = watch.node.session
    for key, payload in payloads:
        session.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK)


def test_a_flood_of_cells_with_open_trials_leaves_memory_flat(tmp_path: Path, endpoint: str) -> None:
    with processes(tmp_path) as procs:
        start(procs, endpoint, tmp_path)
        watch = Watcher(endpoint)
        try:
            figures = run(procs, watch)
        finally:
            watch.close()
        for name, proc in procs.procs.items():
            assert proc.poll() is None, f"{name} died:\n{procs.log(name)[-3000:]}"
            assert "Traceback" not in procs.log(name), procs.log(name)[-3000:]
    print("\nRSS MB (before → peak round 1 → after round 1 → peak round 2 → after round 2):")
    for name, f in figures.items():
        print(f"{name} RSS MB: " + " → ".join(f"{v:.1f}" for v in f))
    for name in ("recorder", "predictor"):
        before, _, after1, _, after2 = figures[name]
        assert after2 - after1 < 8.0, (name, figures[name])  # the second round reuses the first's memory
        assert after1 - before < 40.0, (name, figures[name])


def start(procs: Stack, endpoint: str, tmp_path: Path) -> None:
    procs.start("router", "router", "--listen", endpoint)
    wildcard = ("--connect", endpoint, "--cell", "*", *SHORT)
    procs.start("recorder", "recorder", *wildcard, "--trial-idle-s", str(IDLE_S),
                "--out-file", str(tmp_path / "flood.mcap"))  # fmt: skip
    procs.start("predictor", "predictor", *wildcard)


def run(procs: Stack, watch: Watcher) -> dict[str, list[float]]:
    w = watch
    wait_until(lambda: set(SERVICES) <= w.alive(), 90, "services up")
    pids = {name: procs.procs[name].pid for name in SERVICES}
    probe = f"probe{uuid.uuid4().hex[:6]}"  # any cell: a wildcard service answers for each
    per_cell = {"recorder": 2, "predictor": 1}  # flood messages each takes, per cell

    def status(name: str) -> ServiceStatus:
        return w.status(name, probe, timeout=10.0)

    def flood_seen(s: ServiceStatus) -> int:
        """Flood messages taken or refused so far."""
        taken = s.messages_in.get("tracker/frame", 0) + s.messages_in.get("tracker/trial", 0)
        return taken + s.rejected.get("cell_limit", 0)

    def caught_up(name: str, total: int, held: list[int]) -> bool:
        try:  # a query waits behind the samples queued before it: it may time out meanwhile
            s = status(name)
        except AssertionError:
            return False
        held.append(int(s.extra["cells"]))
        return flood_seen(s) >= total

    time.sleep(2.0)  # settle after start
    figures: dict[str, list[float]] = {name: [rss_mb(pid)] for name, pid in pids.items()}
    cells_sent = 0
    for round_ in (1, 2):
        payloads = flood_payloads(f"{round_}x")
        started = time.monotonic()
        peaks = dict.fromkeys(SERVICES, 0.0)
        held: list[int] = []
        # paced, a batch once every service has taken the one before: a subscriber that cannot
        # keep up with a blocking publisher has its link closed by the router (Zenoh's
        # wait_before_close), and what was queued for it is lost, which would count nothing here
        for first in range(0, len(payloads), BATCH):
            flood(w, payloads[first : first + BATCH])
            cells_sent += len(payloads[first : first + BATCH]) // 2
            for name in SERVICES:
                total = cells_sent * per_cell[name]
                wait_until(partial(caught_up, name, total, held), 60, f"{name} to take the flood")
                peaks[name] = max(peaks[name], rss_mb(pids[name]))
        handled_s = time.monotonic() - started
        del payloads
        final = {name: status(name) for name in SERVICES}
        refused = {name: s.rejected.get("cell_limit", 0) for name, s in final.items()}
        print(
            f"\nround {round_}: {CELLS} cells taken in {handled_s:.1f} s; most cells held {max(held)},"
            f" refused messages (both rounds so far) {refused}"
        )
        for name, s in final.items():  # every message accounted for: taken or refused, none lost
            # (the recorder also refuses the predictions of cells it does not hold)
            exact = flood_seen(s) == cells_sent * per_cell[name]
            assert exact if name == "predictor" else flood_seen(s) >= cells_sent * per_cell[name], (name, s)
            assert s.rejected.keys() == {"cell_limit"}, s.rejected
        assert max(held) <= MAX_CELLS and all(r > 0 for r in refused.values()), (held, refused)
        wait_until(
            lambda: all(status(n).extra["cells"] == 0 for n in SERVICES),
            3 * IDLE_S + 20,
            "the cells to expire",
        )
        recorder = status("recorder")
        # every trial it opened expired and was freed, none is left open
        assert recorder.extra["open_trials"] == 0, recorder.extra
        assert recorder.extra["trials_expired"] == recorder.messages_in["tracker/trial"], recorder
        predictor = status("predictor").extra
        assert predictor["tracks"] == 0 and predictor["cell_publishers"] == 0, predictor
        time.sleep(1.0)
        for name, pid in pids.items():
            figures[name] += [peaks[name], rss_mb(pid)]
    return figures


CHAIN_CELLS = 3000
CHAIN = ("selector", "executor")


def frame_payloads(tag: str) -> list[tuple[str, bytes]]:
    """One frame for each of CHAIN_CELLS new cells (no trial: the selector and executor take none)."""
    out = []
    for k in range(CHAIN_CELLS):
        cell = f"g{tag}{k}"
        frame = TrackerFrame(
            cell=cell, seq=0, frame_seq=0, stamp=0.0, session="flood", trial=0, hand=(0.1, 0.2, 0.3)
        )
        out.append((keys.TRACKER_FRAME.key(cell), encode(frame)))
    return out


def test_a_flood_of_cells_through_selector_and_executor_leaves_memory_flat(
    tmp_path: Path, endpoint: str
) -> None:
    """A selector and a (pybullet UR5) executor serve ``*`` with the short ``max_cells`` and
    ``idle_cell_s``; no predictor, so every held frame is decided at once (``no_predictor``) and
    its target starts a robot in the executor. Two rounds of CHAIN_CELLS new cells: each ends
    with every cell forgotten by both (pairing state, strategies, publishers, robots), and the
    RSS after the second round is where the first left it."""
    with processes(tmp_path) as procs:
        procs.start("router", "router", "--listen", endpoint)
        for name in CHAIN:
            procs.start(name, name, "--connect", endpoint, "--cell", "*", *SHORT)
        watch = Watcher(endpoint)
        try:
            figures = run_chain(procs, watch)
        finally:
            watch.close()
        for name in CHAIN:
            assert procs.procs[name].poll() is None, f"{name} died:\n{procs.log(name)[-3000:]}"
            assert "Traceback" not in procs.log(name), procs.log(name)[-3000:]
    print("\nRSS MB (before → peak round 1 → after round 1 → peak round 2 → after round 2):")
    for name, f in figures.items():
        print(f"{name} RSS MB: " + " → ".join(f"{v:.1f}" for v in f))
    for name in CHAIN:
        before, _, after1, _, after2 = figures[name]
        assert after2 - after1 < 8.0, (name, figures[name])
        assert after1 - before < 40.0, (name, figures[name])


def run_chain(procs: Stack, watch: Watcher) -> dict[str, list[float]]:
    w = watch
    wait_until(lambda: set(CHAIN) <= w.alive(), 90, "services up")
    pids = {name: procs.procs[name].pid for name in CHAIN}
    probe = f"probe{uuid.uuid4().hex[:6]}"
    target = keys.SELECTOR_TARGET.suffix

    def status(name: str) -> ServiceStatus:
        return w.status(name, probe, timeout=10.0)

    def seen(s: ServiceStatus, suffix: str) -> int:
        return s.messages_in.get(suffix, 0) + s.rejected.get("cell_limit", 0)

    def caught_up(sent: int) -> bool:
        try:
            selector, executor = status("selector"), status("executor")
        except AssertionError:
            return False
        if seen(selector, keys.TRACKER_FRAME.suffix) < sent:
            return False
        return seen(executor, target) >= selector.messages_out.get(target, 0)

    time.sleep(2.0)
    figures: dict[str, list[float]] = {name: [rss_mb(pid)] for name, pid in pids.items()}
    sent = 0
    for round_ in (1, 2):
        payloads = frame_payloads(f"{round_}x")
        peaks = dict.fromkeys(CHAIN, 0.0)
        for first in range(0, len(payloads), BATCH // 2):
            flood(w, payloads[first : first + BATCH // 2])
            sent += len(payloads[first : first + BATCH // 2])
            wait_until(partial(caught_up, sent), 60, "the chain to take the flood")
            for name in CHAIN:
                peaks[name] = max(peaks[name], rss_mb(pids[name]))
        selector, executor = status("selector"), status("executor")
        decided = selector.messages_out.get(target, 0)
        print(
            f"\nround {round_}: selector took {selector.messages_in.get('tracker/frame', 0)} frames,"
            f" refused {selector.rejected.get('cell_limit', 0)}; {decided} targets, executor took"
            f" {executor.messages_in.get(target, 0)}, robots now {executor.extra['robots']}"
        )
        assert selector.rejected.keys() == {"cell_limit"}, selector.rejected
        assert decided == selector.messages_in["tracker/frame"] and decided > 0, selector
        # each target taken (a robot made and stepped) or refused: the executor's cells expire a
        # little after the selector's, so it may be full when the selector already has room
        assert seen(executor, target) == decided, executor

        def forgotten() -> bool:
            s, e = status("selector").extra, status("executor").extra
            return s["cells"] == 0 and e["cells"] == 0

        wait_until(forgotten, 3 * IDLE_S + 20, "the cells to expire")
        s, e = status("selector").extra, status("executor").extra
        assert s["pairing_cells"] == s["strategy_cells"] == s["cell_publishers"] == 0, s
        assert e["robots"] == e["cell_publishers"] == 0, e
        assert int(s["cells_expired"]) == sent - int(selector.rejected["cell_limit"]), s
        assert int(e["cells_expired"]) == int(executor.messages_in[target]) > 0, e
        time.sleep(1.0)
        for name, pid in pids.items():
            figures[name] += [peaks[name], rss_mb(pid)]
    return figures
