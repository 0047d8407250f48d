"""A fault-injecting TCP relay: ``python -m services.tools.relay --listen HOST:PORT --to HOST:PORT``.

Every accepted connection is paired with a new connection to ``--to`` and bytes are pumped both
ways, each direction on its own ordered queue, so faults never reorder or corrupt the stream:

- **delay** (``--delay-ms``): every chunk is released ``delay`` after it was read (each way; a
  round trip costs twice that).
- **loss** (``--loss-pct``, ``--stall-ms``): TCP is reliable, so a lost segment never reaches the
  application as a gap: it shows as a retransmission stall. The relay emulates that: with
  probability ``loss_pct`` per chunk the chunk (and, to keep the order, everything behind it) is
  held a further ``stall_ms`` (default 200 ms, about a minimum retransmission timeout).
- **cut** (``cut(seconds)``; ``--cut-every``/stdin ``cut S``): every open connection is closed at
  once (both sides see the connection end, as a crashed link that a keep-alive would detect) and
  the listening socket is closed, so new connections are *refused* for ``seconds``; then it
  listens again. The relay cannot drop bytes silently on a live connection, so a cut is how a link
  failure looks to the endpoints: a reset, then no route for a while. A link that goes down and
  up again without either end noticing (``ip link set down``) is a different fault: the kernel's
  TCP buffers and retransmits, and the bytes arrive late in a burst.

Faults can be changed while it runs: ``Relay.set_faults`` / ``Relay.cut`` from Python (the relay
runs its asyncio loop in a thread: ``Relay.start``), or one command per line on stdin from the
CLI: ``delay 20``, ``loss 5``, ``stall 200``, ``cut 1.0``, ``clear``, ``stats``.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import random
import signal
import sys
import threading
import time
from collections.abc import Coroutine, Sequence
from dataclasses import dataclass, field, replace

CHUNK = 64 * 1024


@dataclass(frozen=True)
class Faults:
    delay_ms: float = 0.0  # each way
    loss_pct: float = 0.0  # probability per chunk of a retransmission stall, %
    stall_ms: float = 200.0  # how long a "lost" chunk is held


@dataclass
class RelayStats:
    connections: int = 0  # accepted and paired
    refused: int = 0  # accepted while cut, or the upstream refused
    cuts: int = 0
    stalls: int = 0
    bytes_up: int = 0  # listen side → upstream
    bytes_down: int = 0
    open_now: int = 0
    events: list[str] = field(default_factory=list)


def parse_hostport(text: str) -> tuple[str, int]:
    host, _, port = text.rpartition(":")
    if not host or not port.isdigit():
        raise ValueError(f"expected HOST:PORT, got {text!r}")
    return host.strip("[]"), int(port)


class Relay:
    """Forward ``listen`` → ``upstream`` with injected delay, stalls and cuts."""

    def __init__(
        self,
        listen: tuple[str, int],
        upstream: tuple[str, int],
        faults: Faults | None = None,
        seed: int | None = None,
    ) -> None:
        self.listen = listen
        self.upstream = upstream
        self.faults = faults or Faults()
        self.stats = RelayStats()
        self._rng = random.Random(seed)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._server: asyncio.Server | None = None
        self._writers: set[asyncio.StreamWriter] = set()
        self._tasks: set[asyncio.Task[None]] = set()
        self._cut_until = 0.0
        self._thread: threading.Thread | None = None
        self._started = threading.Event()
        self._stop: asyncio.Event | None = None

    # -- control (thread-safe) --------------------------------------------------------------------

    def set_faults(self, **changes: float) -> Faults:
        self.faults = replace(self.faults, **changes)
        self._note(f"faults {self.faults}")
        return self.faults

    def cut(self, seconds: float) -> None:
        """Close every connection now and refuse new ones for ``seconds``."""
        loop = self._require_loop()
        asyncio.run_coroutine_threadsafe(self._cut(seconds), loop).result(10)

    @property
    def is_cut(self) -> bool:
        return time.monotonic() < self._cut_until

    # -- running ----------------------------------------------------------------------------------

    def start(self) -> Relay:
        """Run in a daemon thread; returns once listening."""
        self._thread = threading.Thread(target=lambda: asyncio.run(self.serve()), name="relay", daemon=True)
        self._thread.start()
        if not self._started.wait(10):
            raise RuntimeError(f"relay did not start listening on {self.listen}")
        return self

    def close(self) -> None:
        if self._loop is not None and self._stop is not None:
            self._loop.call_soon_threadsafe(self._stop.set)
        if self._thread is not None:
            self._thread.join(10)

    def __enter__(self) -> Relay:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    async def serve(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        await self._open_server()
        self._started.set()
        try:
            await self._stop.wait()
        finally:
            await self._close_server()
            self._abort_all()
            for task in list(self._tasks):
                task.cancel()
            await asyncio.gather(*self._tasks, return_exceptions=True)

    # -- internals --------------------------------------------------------------------------------

    def _require_loop(self) -> asyncio.AbstractEventLoop:
        if self._loop is None:
            raise RuntimeError("the relay is not running")
        return self._loop

    def _note(self, text: str) -> None:
        self.stats.events.append(f"{time.time():.3f} {text}")

    async def _open_server(self) -> None:
        self._server = await asyncio.start_server(self._accept, *self.listen, reuse_address=True)

    async def _close_server(self) -> None:
        if self._server is not None:
            self._server.close()
            with contextlib.suppress(Exception):
                await asyncio.wait_for(self._server.wait_closed(), 2)
            self._server = None

    def _abort_all(self) -> None:
        for writer in list(self._writers):
            transport = writer.transport
            transport.abort()  # RST: both ends see the connection fail now
        self._writers.clear()

    async def _cut(self, seconds: float) -> None:
        self.stats.cuts += 1
        self._cut_until = time.monotonic() + seconds
        self._note(f"cut {seconds} s ({len(self._writers) // 2} connections)")
        await self._close_server()
        self._abort_all()
        self._spawn(self._reopen_after(seconds))

    async def _reopen_after(self, seconds: float) -> None:
        await asyncio.sleep(seconds)
        if self._stop is not None and not self._stop.is_set():
            await self._open_server()
            self._note("link back")

    def _spawn(self, coro: Coroutine[object, object, None]) -> None:
        task = asyncio.ensure_future(coro)
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def _accept(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        if self.is_cut:
            self.stats.refused += 1
            writer.transport.abort()
            return
        try:
            up_reader, up_writer = await asyncio.open_connection(*self.upstream)
        except OSError as err:
            self.stats.refused += 1
            self._note(f"upstream refused: {err}")
            writer.transport.abort()
            return
        self.stats.connections += 1
        self.stats.open_now += 1
        self._writers.update((writer, up_writer))
        try:
            await asyncio.gather(
                self._pump(reader, up_writer, "up"),
                self._pump(up_reader, writer, "down"),
                return_exceptions=True,
            )
        finally:
            self.stats.open_now -= 1
            for w in (writer, up_writer):
                self._writers.discard(w)
                w.transport.abort()

    async def _pump(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter, way: str) -> None:
        """Read chunks, release each at its time, in order (a stall delays what follows it too)."""
        queue: asyncio.Queue[tuple[float, bytes] | None] = asyncio.Queue()
        sender = asyncio.ensure_future(self._send(queue, writer, way))
        last_release = 0.0
        try:
            while True:
                data = await reader.read(CHUNK)
                if not data:
                    break
                faults = self.faults
                release = time.monotonic() + faults.delay_ms / 1e3
                if faults.loss_pct > 0 and self._rng.random() * 100 < faults.loss_pct:
                    release += faults.stall_ms / 1e3
                    self.stats.stalls += 1
                last_release = max(last_release, release)
                queue.put_nowait((last_release, data))
        finally:
            queue.put_nowait(None)
            with contextlib.suppress(BaseException):
                await sender

    async def _send(
        self, queue: asyncio.Queue[tuple[float, bytes] | None], writer: asyncio.StreamWriter, way: str
    ) -> None:
        while True:
            item = await queue.get()
            if item is None:
                with contextlib.suppress(OSError):
                    writer.write_eof()
                return
            release, data = item
            wait = release - time.monotonic()
            if wait > 0:
                await asyncio.sleep(wait)
            if writer.transport.is_closing():
                return
            writer.write(data)
            if way == "up":
                self.stats.bytes_up += len(data)
            else:
                self.stats.bytes_down += len(data)
            await writer.drain()


def _command(relay: Relay, line: str) -> str:
    words = line.split()
    if not words:
        return ""
    name, args = words[0], words[1:]
    if name == "cut" and args:
        relay.cut(float(args[0]))
    elif name in ("delay", "loss", "stall") and args:
        field_name = {"delay": "delay_ms", "loss": "loss_pct", "stall": "stall_ms"}[name]
        relay.set_faults(**{field_name: float(args[0])})
    elif name == "clear":
        relay.set_faults(delay_ms=0.0, loss_pct=0.0)
    elif name != "stats":
        return f"unknown command {line!r} (delay MS | loss PCT | stall MS | cut S | clear | stats)"
    s = relay.stats
    return (
        f"{relay.faults} connections={s.connections} open={s.open_now} refused={s.refused} "
        f"cuts={s.cuts} stalls={s.stalls} up={s.bytes_up} down={s.bytes_down}"
    )


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="python -m services.tools.relay", description=__doc__.split("\n")[0]
    )
    parser.add_argument("--listen", required=True, help="HOST:PORT to accept on")
    parser.add_argument("--to", required=True, help="HOST:PORT to forward to")
    parser.add_argument("--delay-ms", type=float, default=0.0, help="added each way, ms")
    parser.add_argument("--loss-pct", type=float, default=0.0, help="chance per chunk of a stall, %%")
    parser.add_argument("--stall-ms", type=float, default=200.0, help="a stall's length, ms")
    parser.add_argument("--cut-every", type=float, default=0.0, help="cut every S seconds (0: never)")
    parser.add_argument("--cut-s", type=float, default=1.0, help="how long a cut refuses connections, s")
    parser.add_argument("--seed", type=int, default=None)
    parser.add_argument("--no-stdin", action="store_true", help="do not read commands from stdin")
    args = parser.parse_args(argv)
    faults = Faults(args.delay_ms, args.loss_pct, args.stall_ms)
    relay = Relay(parse_hostport(args.listen), parse_hostport(args.to), faults, args.seed).start()
    print(f"relay {args.listen} -> {args.to} {faults}", flush=True)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))  # stop as on Ctrl-C
    try:
        if args.cut_every > 0:

            def cutter() -> None:
                while True:
                    time.sleep(args.cut_every)
                    relay.cut(args.cut_s)
                    print(_command(relay, "stats"), flush=True)

            threading.Thread(target=cutter, name="cutter", daemon=True).start()
        if not args.no_stdin:
            for line in sys.stdin:
                reply = _command(relay, line)
                if reply:
                    print(reply, flush=True)
        threading.Event().wait()  # stdin closed (or not read): keep relaying until interrupted
    except KeyboardInterrupt:
        pass
    finally:
        relay.close()


if __name__ == "__main__":
    main()
