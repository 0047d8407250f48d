"""Shared adapter plumbing: per-cell publishers and the standard ``main`` of a service."""

from __future__ import annotations

import gc
from collections.abc import Callable, Sequence
from typing import Generic, TypeVar

from schemas.keys import Stream
from schemas.messages import Derived, Message
from services.runtime.lineage import Lineage, lineage
from services.runtime.node import Node, Publisher, Received
from services.runtime.settings import ServiceSettings, parse_settings

S = TypeVar("S", bound=ServiceSettings)
D = TypeVar("D", bound=Derived)
M = TypeVar("M", bound=Message)


def answer_with(
    node: Node, stream: Stream[D], source: Message, received: Received, build: Callable[[Lineage], D]
) -> D:
    """Publish on ``stream`` the message ``build`` makes for ``source`` (a message of its cell the
    node took) from its lineage header, and return it: ``build`` is typed by the stream, e.g.
    ``answer_with(node, keys.EXECUTOR_STATE, target, received, lambda h: RobotState(**h, ...))``
    (``h`` is a ``Lineage``, so the model's own fields are what the type checker checks).

    From the cell's ``node.cell_publisher``, so a service serving ``*`` keeps a publisher and its
    seq only while it holds the cell (both go with an idle cell; if the cell comes back, a new
    publisher counts from 0)."""
    pub = node.cell_publisher(stream, source.cell)
    message = build(lineage(source, received, pub.next_seq()))
    pub.put(message)
    return message


class CellPublishers(Generic[M]):
    """One publisher per cell for a stream, declared on first use, for a service that is the source
    of its cells (the tracker bridge replaying a plan: one set per plan, its cells the plan's): they
    are kept as long as this object, whether or not the node holds the cell (a publisher must not
    change under a cell's stream while it runs). A service answering the cells it receives uses
    ``answer_with`` (``node.cell_publisher``), which forgets them with an idle cell."""

    def __init__(self, node: Node, stream: Stream[M]) -> None:
        self._node = node
        self._stream = stream
        self._by_cell: dict[str, Publisher[M]] = {}

    def __getitem__(self, cell: str) -> Publisher[M]:
        pub = self._by_cell.get(cell)
        if pub is None:
            pub = self._by_cell[cell] = self._node.publisher(self._stream, cell)
        return pub


def serve(
    service: str,
    settings_cls: type[S],
    build: Callable[[Node, S], Callable[[], None] | None],
    argv: Sequence[str] | None,
    prepare: Callable[[S], None] | None = None,
    tick_s: float = 0.05,
) -> None:
    """Parse settings, ``prepare`` (before the service announces itself alive), open the node,
    let ``build`` wire it, then dispatch until stopped (``build``'s idle callback runs at least
    every ``tick_s``)."""
    settings = parse_settings(settings_cls, argv)
    if prepare is not None:
        prepare(settings)
    with Node(service, settings) as node:
        on_idle = build(node, settings)
        # What exists now (modules, compiled code, settings) lives as long as the process: freeze
        # it out of the cyclic collector, whose full passes over it stalled a busy predictor for
        # ~40 ms every few seconds (measured with 100 cells).
        gc.collect()
        gc.freeze()
        node.run(on_idle, tick_s)
