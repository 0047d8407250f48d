"""The real selector and predictor processes at 34 Hz: the predictor is killed mid-session and
comes back; the selector keeps one decision per frame throughout."""

from __future__ import annotations

import signal
import time
from pathlib import Path

import numpy as np
import pytest

from schemas import keys
from schemas.messages import TargetDecision, TrackerFrame
from services.dataio.sessions import SESSIONS_DIR, load_session
from services.runtime import Node, Received, ServiceSettings
from services.stack import Stack
from tests.conftest import processes, unique_cell, wait_until

pytestmark = pytest.mark.integration
FRAME_S = 1.0 / 34.0


class Player:
    """Publishes one cell's frames at 34 Hz and keeps the selector's decisions."""

    def __init__(self, endpoint: str, cell: str) -> None:
        self.node = Node("test_player", ServiceSettings(cell=cell, connect=[endpoint]))
        self.cell = cell
        self.pub = self.node.publisher(keys.TRACKER_FRAME, cell)
        self.hands = np.array(
            [f.hand for f in load_session(SESSIONS_DIR / "real" / "kinesis-cc25.mcap").frames]
        )
        self.sent: dict[int, float] = {}  # frame_seq → publication time (monotonic)
        self.decisions: dict[int, TargetDecision] = {}
        self.predictor_events: list[tuple[float, bool]] = []
        self.node.subscribe(keys.SELECTOR_TARGET, self._on_decision)
        self.node.subscribe_liveliness(
            keys.liveliness(cell, "predictor"),
            lambda _k, up: self.predictor_events.append((time.monotonic(), up)),
        )

    def _on_decision(self, d: TargetDecision, _r: Received) -> None:
        assert d.frame_seq not in self.decisions, f"two decisions for frame {d.frame_seq}"
        self.decisions[d.frame_seq] = d

    def play(self, seconds: float) -> None:
        start = time.monotonic()
        for _ in range(round(seconds / FRAME_S)):
            k = len(self.sent)
            while (remaining := start + len(self.sent) * FRAME_S - time.monotonic() + FRAME_S) > 0:
                self.node.poll(min(remaining, 0.005))
            hand = self.hands[k % len(self.hands)]
            self.pub.put(
                TrackerFrame(
                    cell=self.cell,
                    seq=k,
                    frame_seq=k,
                    stamp=k * FRAME_S,
                    session="kill",
                    trial=0,
                    hand=(float(hand[0]), float(hand[1]), float(hand[2])),
                )
            )
            self.sent[k] = time.monotonic()

    def settle(self) -> None:
        wait_until(
            lambda: (self.node.poll(0.01), len(self.decisions) == len(self.sent))[1],
            5,
            "a decision per frame",
        )


def start_predictor(procs: Stack, name: str, endpoint: str, cell: str) -> None:
    procs.start(name, "predictor", "--connect", endpoint, "--cell", cell)


def test_selector_falls_back_within_a_frame_of_the_predictor_going_and_resumes(
    tmp_path: Path, endpoint: str
) -> None:
    cell = unique_cell()
    with processes(tmp_path) as procs:
        procs.start("router", "router", "--listen", endpoint)
        start_predictor(procs, "predictor", endpoint, cell)
        procs.start("selector", "selector", "--connect", endpoint, "--cell", cell, "--strategy", "STD")
        player = Player(endpoint, cell)
        try:
            wait_until(lambda: (player.node.poll(0.05), bool(player.predictor_events))[1], 60, "predictor up")
            selector_token = keys.liveliness(cell, "selector")

            def selector_up() -> bool:
                return any(r.ok for r in player.node.session.liveliness().get(selector_token, timeout=1))

            wait_until(selector_up, 60, "the selector's token", interval=0.1)
            player.play(3.0)
            procs.procs["predictor"].send_signal(signal.SIGKILL)
            killed_at = len(player.sent)
            player.play(2.0)
            start_predictor(procs, "predictor2", endpoint, cell)

            def predictor_back() -> bool:
                player.play(FRAME_S)
                return len(player.predictor_events) >= 3

            wait_until(predictor_back, 60, "a predictor back")
            back_at = len(player.sent)
            player.play(2.0)
            player.settle()
        finally:
            player.node.close()
        selector_log = procs.log("selector")

    n = len(player.sent)
    assert sorted(player.decisions) == list(range(n)), "one decision per frame throughout"
    gone_at = next(t for t, up in player.predictor_events if not up)
    # with the predictor up: decided on its predictions (after its first frames of warm-up)
    # (the last frames before the kill may miss their deadline: the predictor dies with them)
    warm = [player.decisions[k] for k in range(10, killed_at - 3)]
    assert all(not d.fallback for d in warm), [(d.frame_seq, d.fallback_reason) for d in warm if d.fallback]
    # from one frame after the token went away until a predictor is back: all fallbacks, no waiting
    up_again_at = [t for t, up in player.predictor_events if up][1]
    gone = [
        k for k in range(killed_at, back_at) if gone_at + FRAME_S <= player.sent[k] < up_again_at - FRAME_S
    ]
    assert gone, "frames were played while no predictor was alive"
    deadline_misses = sum(
        "deadline" in (player.decisions[k].fallback_reason or "") for k in range(killed_at, back_at)
    )
    print(
        f"\ntoken gone {1e3 * (gone_at - player.sent[killed_at - 1]):.0f} ms after the last frame before"
        f" the kill; {deadline_misses} deadline fallbacks before it,"
        f" {len(gone)} frames decided with no predictor"
    )
    for k in gone:
        d = player.decisions[k]
        assert d.fallback and d.fallback_reason is not None and "no_predictor" in d.fallback_reason, (k, d)
    # decided on predictions again once the new predictor's windows have filled
    assert all(not player.decisions[k].fallback for k in range(back_at + 10, n))
    assert "gone (0 alive)" in selector_log and selector_log.count(" up (1 alive)") >= 2
