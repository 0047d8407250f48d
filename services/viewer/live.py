"""The view fed live: every stream of every cell, received through the router (``runtime.Node``)."""

from __future__ import annotations

import time
from collections.abc import Callable

from schemas import keys
from schemas.messages import Message
from services.runtime import Node, Received, ServiceSettings
from services.viewer.view import View


def follow(
    view: View,
    settings: ServiceSettings,
    seconds: float | None = None,
    on_ready: Callable[[], None] | None = None,
) -> Node:
    """Show what arrives until SIGINT/SIGTERM (or ``seconds``); ``on_ready`` once subscribed.
    Returns the closed node (its counters: what came, what was rejected and why)."""
    end = None if seconds is None else time.monotonic() + seconds

    def on_message(message: Message, received: Received) -> None:
        view.show(message, round(received.recv_wall * 1e9))

    with Node("viewer", settings) as node:
        node.subscribe_all(keys.all_streams("*"), on_message)
        node.on_cell_expired(view.forget)  # idle for the node's idle_cell_s: its state let go
        if on_ready is not None:
            on_ready()

        def on_idle() -> None:
            if end is not None and time.monotonic() >= end:
                node.stop_event.set()

        node.run(on_idle)
    return node
