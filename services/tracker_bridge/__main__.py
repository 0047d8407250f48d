"""Tracker bridge service: the pipeline's clock (``hapticflow serve tracker_bridge``).

Replays recorded sessions at real time, at N× speed, or as fast as the executor acknowledges
(``acked``: frame k+1 leaves once the robot state for frame k is back), once or in a loop. With
``plan`` (a JSON ``ReplayPlan``, what ``hapticflow eval`` writes) it replays many trials side by
side instead, each into a cell of its own, acknowledged per cell; serve it with ``--cell '*'``.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence

from schemas import keys
from schemas.codec import DecodeError
from schemas.messages import RobotState, TrackerFrame
from services.dataio.samples import frame_from_sample
from services.dataio.sessions import FRAME_PERIOD_S, bundled_sessions, load_session
from services.runtime import Node, Received
from services.runtime.service import CellPublishers, serve
from services.tracker_bridge.core import LiveSource, Pacer, Replay
from services.tracker_bridge.flow import Acks, LiveChecks, ReplayStats, rounds
from services.tracker_bridge.live import UdpJsonSource
from services.tracker_bridge.plan import ReplayPlan, interleave
from services.tracker_bridge.settings import BridgeSettings


class Bridge:
    def __init__(self, node: Node, settings: BridgeSettings) -> None:
        self.node, self.settings = node, settings
        paths = settings.sessions or bundled_sessions()
        if not paths and settings.source == "sessions":
            raise FileNotFoundError("no sessions given and none bundled under sessions/")
        self.plan = ReplayPlan.model_validate_json(settings.plan.read_text()) if settings.plan else None
        if self.plan is not None:
            paths = sorted({r.session for r in self.plan.runs})
        self.sessions = [load_session(p) for p in paths] if settings.source == "sessions" else []
        self.replay = Replay(node.cell)
        self.frames = node.publisher(keys.TRACKER_FRAME)
        self.trials = node.publisher(keys.TRACKER_TRIAL)
        self.acks = Acks()
        self.stats = ReplayStats()
        self.alive: set[str] = set()
        self.started_wall: float | None = None
        node.subscribe(keys.EXECUTOR_STATE, self._on_state)
        node.subscribe_liveliness(f"{keys.ROOT}/{node.cell}/alive/*", self._on_liveliness)
        node.status_extra = self._extra

    def _extra(self) -> dict[str, float | int | str]:
        return self.stats.status(time.time() - self.started_wall if self.started_wall else 0.0)

    def _on_state(self, state: RobotState, _received: Received) -> None:
        self.acks.on_state(state.cell, state.frame_seq)

    def _on_liveliness(self, key: str, alive: bool) -> None:
        service = key.rsplit("/", 1)[-1]
        (self.alive.add if alive else self.alive.discard)(service)

    def _wait(self, condition: Callable[[], bool], timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while not condition():
            if self.node.stop_event.is_set() or time.monotonic() > deadline:
                return condition()
            self.node.poll(0.002)
        return True

    def wait_for_pipeline(self) -> None:
        wanted = set(self.settings.wait_for)
        if not self._wait(lambda: wanted <= self.alive, self.settings.wait_timeout_s):
            self.node.log.warning(
                "starting without %s (not alive after %.0f s)",
                sorted(wanted - self.alive),
                self.settings.wait_timeout_s,
            )
        else:
            self.node.log.info("pipeline alive: %s", sorted(self.alive))

    def run(self) -> None:
        s, log = self.settings, self.node.log
        pacer = Pacer(speed=s.speed if s.pacing == "speedup" else 1.0)
        self.wait_for_pipeline()
        self.started_wall = time.time()
        while not self.node.stop_event.is_set():
            for session in self.sessions:
                for out in self.replay.run(session.events):
                    if self.node.stop_event.is_set():
                        return
                    due = None
                    if s.pacing != "acked":
                        due = pacer.due_wall(out.due_stamp, time.time())
                        while (remaining := due - time.time()) > 0 and not self.node.stop_event.is_set():
                            self.node.poll(min(remaining, 0.01))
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
                        self.stats.frame_sent(lag, FRAME_PERIOD_S / pacer.speed)
                        if s.pacing == "acked":
                            self._await_ack(out.message.seq - s.inflight + 1)
                    else:
                        self.node.poll(0)
                log.info("session %s replayed (%d frames so far)", session.path.name, self.stats.published)
            self.stats.loops += 1
            if not s.loop:
                break
        if s.pacing == "acked":
            self._await_ack(self.replay.frame_seq - 1)
        elapsed = time.time() - self.started_wall
        log.info(
            "done: %d frames in %.2f s (%.0f frames/s), %d ack timeouts",
            self.stats.published,
            elapsed,
            self.stats.published / elapsed if elapsed else 0.0,
            self.stats.ack_timeouts,
        )

    def run_plan(self, plan: ReplayPlan) -> None:
        """The plan's runs side by side, a round (one message of every active run) at a time: the
        round leaves in one burst once each of its cells has the robot state of its frame
        ``inflight`` back (``pacing`` is ignored: a plan always goes acked). Bursts let every
        stage take many cells' frames per wake-up and the predictor fit them as one batch."""
        s, log = self.settings, self.node.log
        frames = CellPublishers(self.node, keys.TRACKER_FRAME)
        trials = CellPublishers(self.node, keys.TRACKER_TRIAL)
        last_frame: dict[str, int] = {}
        by_path = {session.path: session for session in self.sessions}
        self.wait_for_pipeline()
        self.started_wall = time.time()
        for round_ in rounds(interleave(plan, by_path)):
            if self.node.stop_event.is_set():
                return
            for cell, out in round_:
                if isinstance(out.message, TrackerFrame):
                    self._await_cell_ack(cell, out.message.seq - s.inflight)
            for cell, out in round_:
                if isinstance(out.message, TrackerFrame):
                    publisher = frames[cell]
                    publisher.put_raw(out.payload) if out.payload is not None else publisher.put(out.message)
                    last_frame[cell] = out.message.seq
                    self.stats.frame_sent(None, FRAME_PERIOD_S)
                else:
                    trials[cell].put(out.message)
            self.node.poll(0)
        for cell, seq in last_frame.items():
            self._await_cell_ack(cell, seq)
        elapsed = time.time() - self.started_wall
        log.info(
            "done: %d frames in %.2f s (%.0f frames/s), %d runs, %d ack timeouts",
            self.stats.published,
            elapsed,
            self.stats.published / elapsed if elapsed else 0.0,
            len(plan.runs),
            self.stats.ack_timeouts,
        )

    def _await_cell_ack(self, cell: str, frame_seq: int) -> None:
        if frame_seq < 0:
            return
        if not self._wait(lambda: self.acks.cell_has(cell, frame_seq), self.settings.ack_timeout_s):
            self.stats.ack_timeouts += 1
            self.node.log.warning(
                "no robot state for frame %d of %s in %.1f s", frame_seq, cell, self.settings.ack_timeout_s
            )

    def run_live(self, source: LiveSource) -> None:
        """Publish each live sample as a frame the moment it arrives (one trial, index 0)."""
        self.started_wall = time.time()
        self.wait_for_pipeline()
        checks = LiveChecks()
        self.node.log.info("live source %s ready", type(source).__name__)
        for item in source.samples():
            if self.node.stop_event.is_set():
                break
            self.node.poll(0)
            if item is None:
                continue
            sample = checks.check(item)
            if isinstance(sample, DecodeError):
                self.node.reject("live", sample)
                continue
            seq = self.replay.frame_seq
            self.replay.frame_seq += 1
            frame = frame_from_sample(
                sample, cell=self.node.cell, seq=seq, session=source.session_id, trial=0
            )
            self.frames.put(frame)
            self.stats.frame_sent(None, FRAME_PERIOD_S)
        source.close()

    def _await_ack(self, frame_seq: int) -> None:
        if frame_seq < 0:
            return
        if not self._wait(lambda: self.acks.has(frame_seq), self.settings.ack_timeout_s):
            self.stats.ack_timeouts += 1
            self.node.log.warning(
                "no robot state for frame %d within %.1f s", frame_seq, self.settings.ack_timeout_s
            )


def main(argv: Sequence[str] | None = None) -> None:
    def build(node: Node, settings: BridgeSettings) -> Callable[[], None] | None:
        bridge = Bridge(node, settings)
        node.install_signal_handlers()
        node.announce()
        if settings.source == "udp":
            bridge.run_live(UdpJsonSource(settings.udp_listen, settings.live_session))
        elif bridge.plan is not None:
            bridge.run_plan(bridge.plan)
        else:
            bridge.run()
        if settings.exit_when_done:
            node.stop_event.set()
        return None

    serve("tracker_bridge", BridgeSettings, build, argv)


if __name__ == "__main__":
    main(sys.argv[1:])
