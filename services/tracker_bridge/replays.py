"""The bridge's three ways to feed the pipeline, each one job: recorded sessions paced or acked
(``SessionReplay``), a plan's runs side by side (``PlanReplay``), a live tracker (``LiveFeed``).
They share a ``Link``: the node, the executor's acknowledgements, the pipeline's liveliness and the
waiting on them. The bookkeeping itself is pure (``flow.py``)."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

from schemas import keys
from schemas.codec import DecodeError
from schemas.messages import RobotState, TrackerFrame
from schemas.timing import FRAME_PERIOD_S
from services.dataio.samples import frame_from_sample
from services.dataio.sessions import SessionFile
from services.runtime import Node, Received
from services.runtime.service import CellPublishers
from services.tracker_bridge.core import LiveSource, Pacer, Replay, TrialMark
from services.tracker_bridge.flow import Acks, LiveTrials, ReplayStats, rounds
from services.tracker_bridge.live_checks import LiveChecks
from services.tracker_bridge.plan import ReplayPlan, interleave
from services.tracker_bridge.settings import BridgeSettings


class Link:
    """What every way of feeding shares: the node, acknowledgements, liveliness, stats, waiting."""

    def __init__(self, node: Node, settings: BridgeSettings) -> None:
        self.node, self.settings = node, settings
        self.acks = Acks()
        self.stats = ReplayStats()
        self.alive: set[str] = set()
        self.started_wall: float | None = None
        node.subscribe(keys.EXECUTOR_STATE, self._on_state)
        node.subscribe_liveliness(f"{keys.ROOT}/{node.cell}/alive/*", self._on_liveliness)
        node.status_extra = self.status

    def status(self) -> dict[str, float | int | str]:
        """What the bridge's status reports of the feed (its ``extra``)."""
        return self.stats.status(time.time() - self.started_wall if self.started_wall else 0.0)

    def _on_state(self, state: RobotState, _received: Received) -> None:
        self.acks.on_state(state.cell, state.frame_seq)

    def _on_liveliness(self, key: str, alive: bool) -> None:
        service = key.rsplit("/", 1)[-1]
        (self.alive.add if alive else self.alive.discard)(service)

    def wait(self, condition: Callable[[], bool], timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while not condition():
            if self.node.stop_event.is_set() or time.monotonic() > deadline:
                return condition()
            self.node.poll(0.002)
        return True

    def wait_for_pipeline(self) -> None:
        wanted = set(self.settings.wait_for)
        if not self.wait(lambda: wanted <= self.alive, self.settings.wait_timeout_s):
            self.node.log.warning(
                "starting without %s (not alive after %.0f s)",
                sorted(wanted - self.alive),
                self.settings.wait_timeout_s,
            )
        else:
            self.node.log.info("pipeline alive: %s", sorted(self.alive))
        self.started_wall = time.time()

    def await_ack(self, frame_seq: int) -> None:
        if frame_seq < 0:
            return
        if not self.wait(lambda: self.acks.has(frame_seq), self.settings.ack_timeout_s):
            self.stats.ack_timeouts += 1
            self.node.log.warning(
                "no robot state for frame %d within %.1f s", frame_seq, self.settings.ack_timeout_s
            )

    def await_cell_ack(self, cell: str, frame_seq: int) -> None:
        if frame_seq < 0:
            return
        if not self.wait(lambda: self.acks.cell_has(cell, frame_seq), self.settings.ack_timeout_s):
            self.stats.ack_timeouts += 1
            self.node.log.warning(
                "no robot state for frame %d of %s in %.1f s", frame_seq, cell, self.settings.ack_timeout_s
            )

    def done(self, what: str) -> None:
        elapsed = time.time() - (self.started_wall or time.time())
        self.node.log.info(
            "done: %d frames in %.2f s (%.0f frames/s)%s, %d ack timeouts",
            self.stats.published,
            elapsed,
            self.stats.published / elapsed if elapsed else 0.0,
            what,
            self.stats.ack_timeouts,
        )


class SessionReplay:
    """Recorded sessions into the served cell: at real time, N× speed, or acked (frame k + inflight
    leaves once the robot state for frame k is back); once or in a loop."""

    def __init__(self, link: Link, sessions: Sequence[SessionFile]) -> None:
        self.link, self.sessions = link, sessions
        self.replay = Replay(link.node.cell)
        self.frames = link.node.publisher(keys.TRACKER_FRAME)
        self.trials = link.node.publisher(keys.TRACKER_TRIAL)

    def run(self) -> None:
        link, s, node = self.link, self.link.settings, self.link.node
        pacer = Pacer(speed=s.speed if s.pacing == "speedup" else 1.0)
        link.wait_for_pipeline()
        while not node.stop_event.is_set():
            for session in self.sessions:
                for out in self.replay.run(session.events):
                    if node.stop_event.is_set():
                        return
                    due = None
                    if s.pacing != "acked":
                        due = pacer.due_wall(out.due_stamp, time.time())
                        while (remaining := due - time.time()) > 0 and not node.stop_event.is_set():
                            node.poll(min(remaining, 0.01))
                    if out.payload is not None:  # the recorded bytes, unchanged
                        (self.frames if isinstance(out.message, TrackerFrame) else self.trials).put_raw(
                            out.payload
                        )
                    elif isinstance(out.message, TrackerFrame):
                        self.frames.put(out.message)
                    else:
                        self.trials.put(out.message)
                    if isinstance(out.message, TrackerFrame):
                        lag = time.time() - due if due is not None else None
                        link.stats.frame_sent(lag, FRAME_PERIOD_S / pacer.speed)
                        if s.pacing == "acked":
                            link.await_ack(out.message.seq - s.inflight + 1)
                    else:
                        node.poll(0)
                node.log.info(
                    "session %s replayed (%d frames so far)", session.path.name, link.stats.published
                )
            link.stats.loops += 1
            if not s.loop:
                break
        if s.pacing == "acked":
            link.await_ack(self.replay.frame_seq - 1)
        link.done("")


class PlanReplay:
    """A plan's runs side by side, each into a cell of its own, a round (one message of every active
    run) at a time: the round leaves in one burst once each of its cells has the robot state of its
    frame ``inflight`` back (``pacing`` is ignored: a plan always goes acked). Bursts let every stage
    take many cells' frames per wake-up and the predictor fit them as one batch."""

    def __init__(self, link: Link, plan: ReplayPlan, sessions: Sequence[SessionFile]) -> None:
        self.link, self.plan = link, plan
        self.by_path = {session.path: session for session in sessions}

    def run(self) -> None:
        link, s, node = self.link, self.link.settings, self.link.node
        frames = CellPublishers(node, keys.TRACKER_FRAME)
        trials = CellPublishers(node, keys.TRACKER_TRIAL)
        last_frame: dict[str, int] = {}
        link.wait_for_pipeline()
        for round_ in rounds(interleave(self.plan, self.by_path)):
            if node.stop_event.is_set():
                return
            for cell, out in round_:
                if isinstance(out.message, TrackerFrame):
                    link.await_cell_ack(cell, out.message.seq - s.inflight)
            for cell, out in round_:
                if isinstance(out.message, TrackerFrame):
                    publisher = frames[cell]
                    publisher.put_raw(out.payload) if out.payload is not None else publisher.put(out.message)
                    last_frame[cell] = out.message.seq
                    link.stats.frame_sent(None, FRAME_PERIOD_S)
                else:
                    trials[cell].put(out.message)
            node.poll(0)
        for cell, seq in last_frame.items():
            link.await_cell_ack(cell, seq)
        link.done(f", {len(self.plan.runs)} runs")


class LiveFeed:
    """A live tracker: each sample published as a frame the moment it arrives, in the trial its
    source's markers say (index 0 without markers); a reading that does not parse, comes from a
    sender not allowed, goes back in time, jumps ahead or exceeds the contract's rate is counted
    as rejected, not published (``live_checks.py``), as is a marker out of turn."""

    def __init__(self, link: Link, source: LiveSource) -> None:
        self.link, self.source = link, source
        self.frames = link.node.publisher(keys.TRACKER_FRAME)
        self.trial_infos = link.node.publisher(keys.TRACKER_TRIAL)
        self.checks = LiveChecks.default()
        self.trials = LiveTrials()
        self.seq = 0
        link.node.status_extra = self._status

    def _status(self) -> dict[str, float | int | str]:
        extra = self.link.status()
        extra["clock_resyncs"] = self.checks.clock.resyncs
        extra.update(self.source.status())
        return extra

    def _mark(self, mark: TrialMark) -> None:
        node = self.link.node
        info = self.trials.on_marker(
            mark.marker,
            cell=node.cell,
            session=self.source.session_id,
            next_frame=self.seq,
            stamp=mark.t + self.checks.clock.shift,
        )
        if isinstance(info, DecodeError):
            node.reject("live", info)
            return
        for one in info:
            node.log.info("live trial %d %s (frame %d)", one.trial, one.phase, one.frame_seq)
            self.trial_infos.put(one)

    def run(self) -> None:
        link, node = self.link, self.link.node
        link.wait_for_pipeline()
        node.log.info("live source %s ready", type(self.source).__name__)
        for item in self.source.samples():
            if node.stop_event.is_set():
                break
            node.poll(0)
            if item is None:
                continue
            if isinstance(item.item, TrialMark):
                self._mark(item.item)
                continue
            judged = self.checks.check(item.item, item.arrived_s)
            if isinstance(judged, DecodeError):
                node.reject("live", judged)
                continue
            if judged.restarted:
                node.log.warning(
                    "live source's clock re-synced at t %.3f (stamp %.3f)", judged.sample.t, judged.stamp
                )
            self.frames.put(
                frame_from_sample(
                    judged.sample,
                    cell=node.cell,
                    seq=self.seq,
                    session=self.source.session_id,
                    trial=self.trials.trial,
                    stamp=judged.stamp,
                )
            )
            self.seq += 1
            self.trials.on_frame()
            link.stats.frame_sent(None, FRAME_PERIOD_S)
        self.source.close()
