"""Tracker bridge service: the pipeline's clock (``hapticflow serve tracker_bridge``).

Replays recorded sessions at real time, at N× speed, or as fast as the executor acknowledges
(``acked``: frame k+1 leaves once the robot state for frame k is back), once or in a loop. With
``plan`` (a JSON ``ReplayPlan``, what ``hapticflow eval`` writes) it replays many trials side by
side instead, each into a cell of its own, acknowledged per cell; serve it with ``--cell '*'``.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence

from services.dataio.sessions import bundled_sessions, load_session
from services.runtime import Node
from services.runtime.service import serve
from services.tracker_bridge.lsl_layout import selectors
from services.tracker_bridge.plan import ReplayPlan
from services.tracker_bridge.replays import Link, LiveFeed, PlanReplay, SessionReplay
from services.tracker_bridge.settings import BridgeSettings
from services.tracker_bridge.udp import UdpJsonSource, check_listen


def build(node: Node, settings: BridgeSettings) -> Callable[[], None] | None:
    """The bridge is the pipeline's clock: its replay (or live feed) runs here, to its end, and
    the service stops after it (``exit_when_done``)."""
    paths = settings.sessions or bundled_sessions()
    if not paths and settings.source == "sessions":
        raise FileNotFoundError("no sessions given and none bundled under sessions/")
    plan = ReplayPlan.model_validate_json(settings.plan.read_text()) if settings.plan else None
    if plan is not None:
        paths = sorted({r.session for r in plan.runs})
    sessions = [load_session(p) for p in paths] if settings.source == "sessions" else []
    link = Link(node, settings)
    feed: SessionReplay | PlanReplay | LiveFeed
    if settings.source == "udp":
        senders = check_listen(settings.udp_listen, settings.udp_allow)
        feed = LiveFeed(link, UdpJsonSource(settings.udp_listen, settings.live_session, senders))
    elif settings.source == "lsl":
        from services.tracker_bridge.lsl import LslSource  # liblsl is loaded only for an LSL source

        streams, markers = selectors(settings.lsl_streams, settings.lsl_markers)
        feed = LiveFeed(link, LslSource(streams, markers, settings.live_session, settings.lsl_resolve_s))
    elif plan is not None:
        feed = PlanReplay(link, plan, sessions)
    else:
        feed = SessionReplay(link, sessions)
    node.install_signal_handlers()
    node.announce()
    feed.run()
    if settings.exit_when_done:
        node.stop_event.set()
    return None


def prepare(settings: BridgeSettings) -> None:
    """A live source beyond loopback, or LSL streams that name nothing, are refused before the node
    opens (one line, exit 2)."""
    if settings.source == "udp":
        check_listen(settings.udp_listen, settings.udp_allow)
    elif settings.source == "lsl":
        selectors(settings.lsl_streams, settings.lsl_markers)


def main(argv: Sequence[str] | None = None) -> None:
    serve("tracker_bridge", BridgeSettings, build, argv, prepare=prepare)


if __name__ == "__main__":
    main(sys.argv[1:])
