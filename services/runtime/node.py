"""A service's Zenoh side: typed publishers and subscribers, counters, queryables, liveliness.

Samples arrive on Zenoh's threads and are queued; ``poll``/``run`` decode and dispatch them on
the service's own thread, so a core never sees two messages at once and never sees bytes.
Bad input is dropped, counted per reason (a ``Rejection``, ``schemas/codec.py``) and per key, and
logged once per burst. Streams are typed by their model (``Stream[M]``, ``schemas/keys.py``): a
subscription's handler takes ``M``, a publisher of the stream puts ``M``.

Every put carries Zenoh source info (the publisher's entity global id), which Zenoh does not send
unless asked: subscribers judge each decoded message's cell and ``seq`` (``admission.py``: per key
and publisher with ``SeqGuard``, ``seq.py``), and a restart is a new publisher taking a key over,
not a seq of 0. A service serving ``*`` holds at most ``max_cells`` cells (``CellMap``,
``cells.py``): a message for one more is rejected (``cell_limit``); a cell idle for
``idle_cell_s`` is forgotten and the callbacks registered with ``on_cell_expired`` free what the
service kept for it; the freed memory goes back to the system at the next sweep (at most once a
second).
"""

from __future__ import annotations

import logging
import queue
import signal
import threading
import time
from collections import Counter, defaultdict
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Generic, NoReturn, Protocol, TypeVar

import zenoh

from schemas import keys
from schemas.codec import (
    MAX_ATTACHMENT_BYTES,
    DecodeError,
    Rejection,
    check_size,
    decode,
    decode_attachment,
    encode,
    encode_attachment,
    encoding_for,
)
from schemas.keys import Stream
from schemas.messages import Message, Reply, ServiceConfig, ServiceStatus
from services.runtime.admission import Rejected, judge_cell, judge_seq
from services.runtime.cells import CellMap
from services.runtime.memory import return_freed_memory
from services.runtime.seq import PublisherId, SeqGuard
from services.runtime.session import open_session
from services.runtime.settings import ServiceSettings

M = TypeVar("M", bound=Message)
BURST_S = 5.0
MAX_REJECTED_KEYS = 256  # keys counted apart in ``rejected_by_key``; the rest under OTHER_KEYS
OTHER_KEYS = "<other keys>"
SWEEP_S = 1.0  # idle cells and seq lines are looked for at most this often


class _Declared(Protocol):
    """A Zenoh entity the node declared (subscriber, queryable, token): undeclared on close."""

    def undeclare(self) -> object: ...


def publisher_id(sample: zenoh.Sample) -> PublisherId:
    """``zid/eid`` of the entity that published ``sample`` (None: it sent no source info)."""
    info = sample.source_info
    if info is None:
        return None
    source = info.source_id
    return f"{source.zid}/{source.eid}"


@dataclass(frozen=True)
class Received:
    """What the adapter knows of a sample besides its message."""

    key: str
    cell: str
    recv_wall: float
    pub_wall: float | None
    payload: bytes
    # checked seq only: its stream does not continue what came before on the key (a new
    # publisher took the key over, e.g. a restarted process; or the line re-synced after a jump)
    restarted: bool = False
    publisher: PublisherId = None  # the publishing entity, ``zid/eid``, if it sent source info


@dataclass
class _Subscription(Generic[M]):
    stream: Stream[M] | None  # None: any stream, the model named by each sample's key
    handler: Callable[[M, Received], None]
    check_seq: bool
    served_cell: str


def _nothing() -> None:
    return None


class Publisher(Generic[M]):
    """Publishes ``M`` on one stream of one cell: encodes, stamps the attachment, counts
    (``Node.publisher(keys.TRACKER_FRAME)`` is a ``Publisher[TrackerFrame]``).

    Every put carries Zenoh source info (Zenoh sends none unless given): the publisher's entity
    global id, new for every publisher and process, is how a subscriber tells a restarted
    publisher from the same one counting from 0 again (``seq.py``).

    ``declare=False`` (a service serving ``*``, one publisher per cell) publishes from the session
    instead of declaring a Zenoh publisher on the cell's key: Zenoh keeps a resource for every key
    a publisher was ever declared on, undeclared or not (measured: ~4 KB per key, never freed),
    so one declared per cell would grow with every cell ever served; puts leave nothing. Its
    identity is that of a publisher declared and undeclared at once on the stream's wildcard key
    (the same key every time, which leaves nothing either).
    """

    def __init__(self, node: Node, stream: Stream[M], cell: str, *, declare: bool = True) -> None:
        self._node = node
        self.stream: Stream[M] = stream
        self.key = stream.key(cell)
        self._encoding = zenoh.Encoding(encoding_for(stream.model))
        self._declared: zenoh.Publisher | None = None
        if declare:
            self._declared = node.session.declare_publisher(
                self.key,
                encoding=self._encoding,
                congestion_control=zenoh.CongestionControl.BLOCK,
                reliability=zenoh.Reliability.RELIABLE,
            )
            self.id = self._declared.id
        else:
            identity = node.session.declare_publisher(stream.key("*"))
            self.id = identity.id
            identity.undeclare()
        self._sn = 0
        self._seq = 0  # the header seq of the messages it publishes, if it numbers them (next_seq)

    def next_seq(self) -> int:
        """The ``seq`` for this publisher's next message: 0, 1, 2 … (per publisher, as the
        contract says; a new publisher, e.g. for a cell served again, counts from 0)."""
        seq = self._seq
        self._seq += 1
        return seq

    @property
    def _pub(self) -> zenoh.Publisher:
        """The declared Zenoh publisher (its matching status tells whether anyone listens)."""
        assert self._declared is not None, "a publisher made with declare=False"
        return self._declared

    def put(self, message: M) -> None:
        """Publish ``message``, a message of this publisher's stream's model."""
        self.put_raw(encode(message))

    def put_raw(self, payload: bytes) -> None:
        """Publish already-encoded bytes (a recorded frame replayed as it was stored)."""
        attachment = encode_attachment(time.time())
        source = zenoh.SourceInfo(self.id, self._sn)
        if self._declared is not None:
            self._declared.put(payload, attachment=attachment, source_info=source)
        else:  # reliable is Zenoh's default; blocking, as the declared ones
            self._node.session.put(
                self.key,
                payload,
                encoding=self._encoding,
                congestion_control=zenoh.CongestionControl.BLOCK,
                attachment=attachment,
                source_info=source,
            )
        self._sn += 1
        self._node.count_out(self.stream.suffix)

    def undeclare(self) -> None:
        if self._declared is not None:
            self._declared.undeclare()


class RawPublisher:
    """Publishes bytes already in their wire format on one key outside hapticflow's streams (which
    are ``hri/**`` and msgpack for everything that reads them): the ros2 adapter's CDR for
    zenoh-bridge-ros2dds. The payload is all a receiver gets: no attachment, no source info (the
    bridge writes the payload to DDS as it is). Dropped under congestion (Zenoh's ``DROP``): a
    slow receiver beyond a bridge never holds the service back. Counted in the node's
    ``messages_out`` under ``counted_as``. ``declare=False`` (a service serving ``*``) puts from
    the session instead of declaring a publisher per key (see ``Publisher``)."""

    def __init__(self, node: Node, key: str, encoding: str, counted_as: str, *, declare: bool = True) -> None:
        if key == keys.ROOT or key.startswith(f"{keys.ROOT}/"):
            raise ValueError(f"{key}: {keys.ROOT}/** carries hapticflow's msgpack streams, not raw bytes")
        self._node = node
        self.key = key
        self.counted_as = counted_as
        self._encoding = zenoh.Encoding(encoding)
        self._declared: zenoh.Publisher | None = None
        if declare:
            self._declared = node.session.declare_publisher(
                key,
                encoding=self._encoding,
                congestion_control=zenoh.CongestionControl.DROP,
                reliability=zenoh.Reliability.RELIABLE,
            )

    def put(self, payload: bytes) -> None:
        if self._declared is not None:
            self._declared.put(payload)
        else:
            self._node.session.put(
                self.key, payload, encoding=self._encoding, congestion_control=zenoh.CongestionControl.DROP
            )
        self._node.count_out(self.counted_as)

    def undeclare(self) -> None:
        if self._declared is not None:
            self._declared.undeclare()


class Node:
    """One service process's connection to the pipeline."""

    def __init__(self, service: str, settings: ServiceSettings) -> None:
        self.service = service
        self.settings = settings
        self.cell = settings.cell
        self.log = logging.getLogger(f"hapticflow.{service}")
        self.started = time.monotonic()
        self.stop_event = threading.Event()
        self.messages_in: Counter[str] = Counter()
        self.messages_out: Counter[str] = Counter()
        # by Rejection, each its own string: rejected["schema"] is rejected[Rejection.SCHEMA]
        self.rejected: Counter[str] = Counter()
        self.rejected_by_key: defaultdict[str, Counter[str]] = defaultdict(Counter)
        self.last_rejection: str | None = None
        self.fallbacks = 0
        self.deadline_misses = 0
        self.status_extra: Callable[[], dict[str, float | int | str]] = dict
        # a dropped input: its key, why, and its bytes if they were copied out of Zenoh (b"" if not:
        # too large, or over the cell limit, are refused before a byte is copied)
        self.on_reject: Callable[[str, DecodeError, bytes], None] | None = None
        self._at_close: list[Callable[[], None]] = []
        self._inbox: queue.SimpleQueue[tuple[Callable[[zenoh.Sample, float], None], zenoh.Sample, float]] = (
            queue.SimpleQueue()
        )
        self._seq = SeqGuard(max(64, 4 * settings.max_cells))
        self.cells: CellMap[None] = CellMap(settings.max_cells, settings.idle_cell_s)  # serving "*"
        self._cell_expired: list[Callable[[str], None]] = []
        self._cells_freed = False  # cells forgotten since the last sweep: their memory goes back then
        self._cell_publishers: dict[str, dict[str, Publisher[Any]]] = {}  # cell → stream suffix → it
        self.cells_refused = 0  # messages refused for a cell beyond max_cells
        self._next_sweep = 0.0
        self._bursts: dict[tuple[str, Rejection], list[float]] = {}
        self._declared: list[_Declared] = []
        self.log.info("settings %s", settings.model_dump_json())
        self.session = open_session(settings.zenoh, settings.connect)
        # A wildcard service (cell "*") declares its token and queryables on hri/*/..., which
        # intersects every cell's key, so it answers for each cell it serves.
        status_cell = self.cell
        self._declared.append(
            self.session.declare_queryable(keys.config_key(status_cell, service), self._reply_config)
        )
        self._declared.append(
            self.session.declare_queryable(keys.status_key(status_cell, service), self._reply_status)
        )
        self._token: zenoh.LivelinessToken | None = None  # declared by announce(), after the subscriptions

    def announce(self) -> None:
        """Declare the liveliness token: others may rely on this service from now on.

        Called after the subscriptions are declared, which Zenoh delivers in order on the same
        link, so a peer that sees the token can count on its messages being received.
        """
        if self._token is None:
            self._token = self.session.liveliness().declare_token(keys.liveliness(self.cell, self.service))

    # -- publishing ---------------------------------------------------------------------------

    def publisher(self, stream: Stream[M], cell: str | None = None) -> Publisher[M]:
        """A publisher of ``stream`` for ``cell``; serving ``*``, one that declares nothing in
        Zenoh per cell (see ``Publisher``)."""
        return Publisher(self, stream, cell or self.cell, declare=self.cell != "*")

    def cell_publisher(self, stream: Stream[M], cell: str) -> Publisher[M]:
        """The publisher of ``stream`` for ``cell``, made on first use and kept while the cell is
        served: serving ``*``, forgotten with the cell when it goes idle (a cell not held gets a
        publisher that is not kept), so what a service publishes per cell stays bounded too."""
        if self.cell == "*" and cell not in self.cells:
            return self.publisher(stream, cell)
        by_stream = self._cell_publishers.setdefault(cell, {})
        kept: Publisher[M] | None = by_stream.get(stream.suffix)  # the suffix's: of stream's model
        if kept is None:
            kept = by_stream[stream.suffix] = self.publisher(stream, cell)
        return kept

    def raw_publisher(self, key: str, counted_as: str, encoding: str = "application/cdr") -> RawPublisher:
        """A publisher of bytes as they are on ``key``, a key outside ``hri/**`` (``RawPublisher``);
        serving ``*``, one that declares nothing in Zenoh."""
        return RawPublisher(self, key, encoding, counted_as, declare=self.cell != "*")

    def count_out(self, suffix: str) -> None:
        self.messages_out[suffix] += 1

    # -- subscribing --------------------------------------------------------------------------

    def subscribe(
        self,
        stream: Stream[M],
        handler: Callable[[M, Received], None],
        *,
        cell: str | None = None,
        check_seq: bool = True,
    ) -> None:
        """Deliver valid ``stream`` messages to ``handler`` on the service thread (a handler of
        the stream's model: ``subscribe(keys.TRACKER_FRAME, h)`` takes ``h(TrackerFrame, Received)``)."""
        served = cell or self.cell
        sub: _Subscription[M] = _Subscription(stream, handler, check_seq, served)

        def deliver(sample: zenoh.Sample, recv_wall: float) -> None:
            self._dispatch(sub, sample, recv_wall)

        self._queue_samples(stream.key(served), deliver)

    def subscribe_all(self, key_expr: str, handler: Callable[[Message, Received], None]) -> None:
        """Every valid stream message under ``key_expr`` (e.g. ``hri/**``), whatever its model."""
        sub: _Subscription[Message] = _Subscription(None, handler, False, "*")

        def deliver(sample: zenoh.Sample, recv_wall: float) -> None:
            self._dispatch(sub, sample, recv_wall)

        self._queue_samples(key_expr, deliver)

    def subscribe_raw(self, key_expr: str, handler: Callable[[str, bytes, float], None]) -> None:
        """``handler(key, payload, recv_wall)`` on the service thread, nothing decoded: for tools
        that store or time bytes and decode later (a benchmark's load generator)."""

        def deliver(sample: zenoh.Sample, recv_wall: float) -> None:
            handler(str(sample.key_expr), sample.payload.to_bytes(), recv_wall)

        self._queue_samples(key_expr, deliver)

    def _queue_samples(self, key_expr: str, deliver: Callable[[zenoh.Sample, float], None]) -> None:
        """Subscribe: each sample is queued, stamped with its arrival time, for the service thread."""
        self._declared.append(
            self.session.declare_subscriber(
                key_expr, lambda sample: self._inbox.put((deliver, sample, time.time()))
            )
        )

    def subscribe_liveliness(self, key_expr: str, on_change: Callable[[str, bool], None]) -> None:
        """``on_change(key, alive)`` on the service thread for tokens matching key_expr."""

        def deliver(sample: zenoh.Sample, _recv_wall: float) -> None:
            on_change(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)

        self._declared.append(
            self.session.liveliness().declare_subscriber(
                key_expr, lambda sample: self._inbox.put((deliver, sample, time.time())), history=True
            )
        )

    def poll(self, timeout: float) -> int:
        """Handle queued samples for up to ``timeout`` s (returns after the first batch)."""
        handled = 0
        try:
            item = self._inbox.get(timeout=timeout) if timeout > 0 else self._inbox.get_nowait()
        except queue.Empty:
            self._sweep()
            return 0
        while True:
            deliver, sample, recv_wall = item
            deliver(sample, recv_wall)
            handled += 1
            try:
                item = self._inbox.get_nowait()
            except queue.Empty:
                self._sweep()
                return handled

    # -- bounded per-cell state ---------------------------------------------------------------

    def on_cell_expired(self, callback: Callable[[str], None]) -> None:
        """``callback(cell)`` on the service thread when a served cell has been idle ``idle_cell_s``
        (serving ``*``): forget what is kept for it. Its next message admits it afresh."""
        self._cell_expired.append(callback)

    def _sweep(self) -> None:
        now = time.monotonic()
        if now < self._next_sweep:
            return
        self._next_sweep = now + min(SWEEP_S, self.settings.idle_cell_s / 4)
        self._expire_cells(now)
        self._seq.expire(time.time())
        if self._cells_freed:  # once a sweep, however many were forgotten since (on admission too)
            self._cells_freed = False
            return_freed_memory()

    def _expire_cells(self, now: float) -> None:
        expired = self.cells.expire(now)
        for cell, _ in expired:
            for pub in self._cell_publishers.pop(cell, {}).values():
                pub.undeclare()
            for callback in self._cell_expired:
                try:
                    callback(cell)
                except Exception:  # a core's bug must not stop the service
                    self.log.exception("forgetting idle cell %s failed", cell)
        if expired:
            self._cells_freed = True
            self.log.info(
                "%d idle cells forgotten (no message for %.0f s), %d held",
                len(expired),
                self.settings.idle_cell_s,
                len(self.cells),
            )

    def _admit_cell(self, cell: str, key: str) -> None:
        now = time.monotonic()
        if cell not in self.cells and len(self.cells) >= self.cells.max_cells:
            self._expire_cells(now)  # make room, and let the service forget the idle ones first
        if not self.cells.admit(cell, now, _nothing):
            self._refuse_cell(cell, key)

    def _refuse_cell(self, cell: str, key: str) -> NoReturn:
        self.cells_refused += 1
        raise DecodeError(
            Rejection.CELL_LIMIT,
            f"cell {cell!r} on {key}: {len(self.cells)} cells held (max_cells), none idle"
            f" {self.settings.idle_cell_s:.0f} s",
        )

    def run(self, on_idle: Callable[[], None] | None = None, tick_s: float = 0.05) -> None:
        """Dispatch until SIGINT/SIGTERM; ``on_idle`` runs at least every ``tick_s``."""
        self.install_signal_handlers()
        self.announce()
        while not self.stop_event.is_set():
            self.poll(tick_s)
            if on_idle is not None:
                on_idle()

    def _dispatch(self, sub: _Subscription[Any], sample: zenoh.Sample, recv_wall: float) -> None:
        key = str(sample.key_expr)
        parsed = keys.parse_key(key)
        suffix = parsed.suffix
        payload = b""
        try:
            model = sub.stream.model if sub.stream is not None else parsed.model
            if model is None or not issubclass(model, Message):
                raise DecodeError(Rejection.UNKNOWN_KEY, f"no stream is published on key {key}")
            if sub.served_cell == "*" and not self.cells.has_room(parsed.cell, time.monotonic()):
                self._refuse_cell(parsed.cell, key)  # before the payload is even decoded
            check_size(len(sample.payload), model)  # before a byte is copied out of Zenoh
            payload = sample.payload.to_bytes()
            message = decode(payload, model)
            judged = judge_cell(message.cell, key=key, key_cell=parsed.cell, served=sub.served_cell)
            if isinstance(judged, Rejected):
                raise judged.error()
            if sub.served_cell == "*":
                self._admit_cell(message.cell, key)
            publisher = publisher_id(sample)
            restarted = False
            if sub.check_seq:
                judged = judge_seq(self._seq, key, publisher, message.seq, recv_wall)
                if isinstance(judged, Rejected):
                    raise judged.error()
                restarted = judged.restarted
        except DecodeError as err:
            self.reject(key, err, payload)
            return
        self.messages_in[suffix] += 1
        attachment = sample.attachment
        # copied out of Zenoh only if it can be one (a pub_wall: ~19 bytes)
        raw = (
            attachment.to_bytes()
            if attachment is not None and len(attachment) <= MAX_ATTACHMENT_BYTES
            else None
        )
        pub_wall = decode_attachment(raw)
        try:
            sub.handler(
                message, Received(key, message.cell, recv_wall, pub_wall, payload, restarted, publisher)
            )
        except Exception as exc:  # a core's bug must not stop the service: count it, log it, go on
            self.log.exception("handler failed on %s seq %s", key, message.seq)
            self.reject(key, DecodeError(Rejection.HANDLER_ERROR, f"{type(exc).__name__}: {exc}"))

    # -- bad input ----------------------------------------------------------------------------

    def reject(self, key: str, err: DecodeError, payload: bytes = b"") -> None:
        """Count and log (once per burst per key and reason) a dropped input (``payload``: its
        bytes, if they were copied)."""
        if self.on_reject is not None:
            self.on_reject(key, err, payload)
        # a peer publishing under ever new keys (hri/** takes any) must not grow the counters, the
        # burst log state and the status reply without bound
        counted = key
        if key not in self.rejected_by_key and len(self.rejected_by_key) >= MAX_REJECTED_KEYS:
            counted = OTHER_KEYS
        self.rejected[err.reason] += 1
        self.rejected_by_key[counted][err.reason] += 1
        self.last_rejection = f"{key}: {err}"
        now = time.monotonic()
        burst = self._bursts.get((counted, err.reason))
        if burst is None or now - burst[0] > BURST_S:
            suppressed = int(burst[1]) if burst else 0
            more = f" ({suppressed} more since the last report)" if suppressed else ""
            self.log.warning("rejected on %s: %s%s", key, err, more)
            self._bursts[(counted, err.reason)] = [now, 0]
        else:
            burst[1] += 1

    # -- queryables ---------------------------------------------------------------------------

    def status(self) -> ServiceStatus:
        return ServiceStatus(
            service=self.service,
            cell=self.cell,
            uptime_s=time.monotonic() - self.started,
            messages_in=dict(self.messages_in),
            messages_out=dict(self.messages_out),
            rejected=dict(self.rejected),
            # on a Zenoh thread while the service thread counts: copy the items first (list() is
            # one C-level pass, atomic under the GIL; a Python loop over the live dict is not)
            rejected_by_key={k: dict(v) for k, v in list(self.rejected_by_key.items())},
            last_rejection=self.last_rejection,
            fallbacks=self.fallbacks,
            deadline_misses=self.deadline_misses,
            extra={**self._runtime_extra(), **self.status_extra()},
        )

    def _runtime_extra(self) -> dict[str, float | int | str]:
        if self.cell != "*":
            return {}
        return {
            "cells": len(self.cells),
            "cells_expired": self.cells.expired,
            "cells_refused": self.cells_refused,
            "cell_publishers": len(self._cell_publishers),  # cells with publishers kept
        }

    def _reply(self, query: zenoh.Query, message: Reply) -> None:
        query.reply(query.key_expr, encode(message), encoding=zenoh.Encoding(encoding_for(type(message))))

    def _reply_status(self, query: zenoh.Query) -> None:
        self._reply(query, self.status())

    def _reply_config(self, query: zenoh.Query) -> None:
        settings = self.settings.model_dump(mode="json")
        self._reply(query, ServiceConfig(service=self.service, cell=self.cell, settings=settings))

    # -- lifecycle ----------------------------------------------------------------------------

    def install_signal_handlers(self) -> None:
        if threading.current_thread() is not threading.main_thread():
            return
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: self.stop_event.set())

    def at_close(self, callback: Callable[[], None]) -> None:
        """Run ``callback`` after the session is closed (e.g. finish a file)."""
        self._at_close.append(callback)

    def close(self) -> None:
        self.log.info(
            "stopping: in %s out %s rejected %s",
            dict(self.messages_in),
            dict(self.messages_out),
            dict(self.rejected),
        )
        try:
            if self._token is not None:
                self._token.undeclare()
            for entity in self._declared:
                entity.undeclare()
        finally:
            self.session.close()
            for callback in self._at_close:
                callback()

    def __enter__(self) -> Node:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
