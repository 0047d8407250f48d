"""A service's Zenoh side: typed publishers and subscribers, counters, queryables, liveliness.

Samples arrive on Zenoh's threads and are queued; ``poll``/``run`` decode and dispatch them on
the service's own thread, so a core never sees two messages at once and never sees bytes.
Bad input is dropped, counted per reason and per key, and logged once per burst.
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
from typing import Any, Generic, TypeVar

import zenoh
from pydantic import BaseModel

from schemas import keys
from schemas.codec import (
    DecodeError,
    check_size,
    decode,
    decode_attachment,
    encode,
    encode_attachment,
    encoding_for,
)
from schemas.keys import Stream
from schemas.messages import Message, ServiceConfig, ServiceStatus
from services.runtime.session import open_session
from services.runtime.settings import ServiceSettings

M = TypeVar("M", bound=Message)
BURST_S = 5.0
MAX_REJECTED_KEYS = 256  # keys counted apart in ``rejected_by_key``; the rest under OTHER_KEYS
OTHER_KEYS = "<other keys>"


@dataclass(frozen=True)
class Received:
    """What the adapter knows of a sample besides its message."""

    key: str
    cell: str
    recv_wall: float
    pub_wall: float | None
    payload: bytes
    restarted: bool = False  # its publisher started counting again: seq 0 after a higher one


@dataclass
class _Subscription(Generic[M]):
    stream: Stream | None  # None: any stream, the model named by each sample's key
    handler: Callable[[M, Received], None]
    check_seq: bool
    served_cell: str


class Publisher(Generic[M]):
    """Publishes ``M`` on one stream of one cell: encodes, stamps the attachment, counts."""

    def __init__(self, node: Node, stream: Stream, cell: str) -> None:
        self._node = node
        self.stream = stream
        self.key = stream.key(cell)
        self._pub = node.session.declare_publisher(
            self.key,
            encoding=zenoh.Encoding(encoding_for(stream.model)),
            congestion_control=zenoh.CongestionControl.BLOCK,
            reliability=zenoh.Reliability.RELIABLE,
        )

    def put(self, message: M) -> None:
        self.put_raw(encode(message))

    def put_raw(self, payload: bytes) -> None:
        """Publish already-encoded bytes (a recorded frame replayed as it was stored)."""
        self._pub.put(payload, attachment=encode_attachment(time.time()))
        self._node.count_out(self.stream.suffix)

    def undeclare(self) -> None:
        self._pub.undeclare()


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
        self.rejected: Counter[str] = Counter()
        self.rejected_by_key: defaultdict[str, Counter[str]] = defaultdict(Counter)
        self.last_rejection: str | None = None
        self.fallbacks = 0
        self.deadline_misses = 0
        self.status_extra: Callable[[], dict[str, float | int | str]] = dict
        self.on_reject: Callable[[str, DecodeError], None] | None = None
        self._at_close: list[Callable[[], None]] = []
        self._inbox: queue.SimpleQueue[tuple[Callable[[zenoh.Sample, float], None], zenoh.Sample, float]] = (
            queue.SimpleQueue()
        )
        self._last_seq: dict[str, int] = {}
        self._bursts: dict[tuple[str, str], list[float]] = {}
        self._declared: list[Any] = []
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
        self._token: Any = None  # declared by announce(), once the subscriptions are in place

    def announce(self) -> None:
        """Declare the liveliness token: others may rely on this service from now on.

        Called after the subscriptions are declared, which Zenoh delivers in order on the same
        link, so a peer that sees the token can count on its messages being received.
        """
        if self._token is None:
            self._token = self.session.liveliness().declare_token(keys.liveliness(self.cell, self.service))

    # -- publishing ---------------------------------------------------------------------------

    def publisher(self, stream: Stream, cell: str | None = None) -> Publisher[Any]:
        return Publisher(self, stream, cell or self.cell)

    def count_out(self, suffix: str) -> None:
        self.messages_out[suffix] += 1

    # -- subscribing --------------------------------------------------------------------------

    def subscribe(
        self,
        stream: Stream,
        handler: Callable[[M, Received], None],
        *,
        cell: str | None = None,
        check_seq: bool = True,
    ) -> None:
        """Deliver valid ``stream`` messages to ``handler`` on the service thread."""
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
            return 0
        while True:
            deliver, sample, recv_wall = item
            deliver(sample, recv_wall)
            handled += 1
            try:
                item = self._inbox.get_nowait()
            except queue.Empty:
                return handled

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
                raise DecodeError("unknown_key", f"no stream is published on key {key}")
            check_size(len(sample.payload), model)  # before a byte is copied out of Zenoh
            payload = sample.payload.to_bytes()
            message = decode(payload, model)
            key_cell = parsed.cell
            if message.cell != key_cell or (sub.served_cell != "*" and message.cell != sub.served_cell):
                raise DecodeError(
                    "wrong_cell", f"message for cell {message.cell!r} on {key} (serving {sub.served_cell!r})"
                )
            restarted = False
            if sub.check_seq:
                last = self._last_seq.get(key)
                # seq 0 after a higher one is a restarted publisher, which starts counting again
                restarted = message.seq == 0 and last is not None and last > 0
                if last is not None and message.seq <= last and not restarted:
                    reason = "duplicate_seq" if message.seq == last else "out_of_order"
                    raise DecodeError(reason, f"seq {message.seq} after {last} on {key}")
                self._last_seq[key] = message.seq
        except DecodeError as err:
            self.reject(key, err)
            return
        self.messages_in[suffix] += 1
        attachment = sample.attachment
        pub_wall = decode_attachment(attachment.to_bytes() if attachment is not None else None)
        try:
            sub.handler(message, Received(key, message.cell, recv_wall, pub_wall, payload, restarted))
        except Exception as exc:  # a core's bug must not stop the service: count it, log it, go on
            self.log.exception("handler failed on %s seq %s", key, message.seq)
            self.reject(key, DecodeError("handler_error", f"{type(exc).__name__}: {exc}"))

    # -- bad input ----------------------------------------------------------------------------

    def reject(self, key: str, err: DecodeError) -> None:
        """Count and log (once per burst per key and reason) a dropped input."""
        if self.on_reject is not None:
            self.on_reject(key, err)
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
            rejected_by_key={k: dict(v) for k, v in self.rejected_by_key.items()},
            last_rejection=self.last_rejection,
            fallbacks=self.fallbacks,
            deadline_misses=self.deadline_misses,
            extra=self.status_extra(),
        )

    def _reply(self, query: zenoh.Query, message: BaseModel) -> None:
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
