"""The live tracker's socket: one JSON datagram per sample (``live.py`` parses it).

It binds to loopback unless told which senders to take samples from (``Senders``): a tracker on
another machine is named by its address (or network), and anything from elsewhere is dropped and
counted (``sender_refused``) before a byte of it is parsed. A datagram over ``MAX_DATAGRAM_BYTES``
is refused on its size alone (read with ``MSG_TRUNC``, so its real length is known). Where the
platform reports them (Linux's ``SO_RXQ_OVFL``), the datagrams the kernel dropped because the
socket's queue was full are counted too (``kernel_drops``), and each datagram carries the kernel's
receive time (``SO_TIMESTAMPNS``), so the rate bound and the clock judge when datagrams arrived,
not when a busy bridge got round to them.
"""

from __future__ import annotations

import ipaddress
import socket
import struct
import sys
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Final

from schemas.codec import Rejection
from services.addresses import is_loopback_host
from services.dataio.samples import TrackerSample
from services.runtime.refusal import StartRefused
from services.tracker_bridge.core import Reading
from services.tracker_bridge.live import MAX_DATAGRAM_BYTES, BadSample, sample_from_datagram

Network = ipaddress.IPv4Network | ipaddress.IPv6Network
LOOPBACK: Final[tuple[Network, ...]] = (ipaddress.ip_network("127.0.0.0/8"), ipaddress.ip_network("::1/128"))
# Linux's (asm-generic/socket.h); Python's socket module names neither
SO_RXQ_OVFL: Final = getattr(socket, "SO_RXQ_OVFL", 40)
SO_TIMESTAMPNS: Final = getattr(socket, "SO_TIMESTAMPNS", 35)
_DROPS = struct.Struct("=I")  # SO_RXQ_OVFL's datum: a 32-bit count of drops since the socket opened
_TIMESPEC = struct.Struct("=qq")  # SO_TIMESTAMPNS's: struct timespec (CLOCK_REALTIME) on 64-bit Linux


class ListenRefused(StartRefused):
    """A listen address the bridge must not bind: the message is the one line to print."""


def split_listen(listen: str) -> tuple[str, int]:
    """``host:port`` (``[::1]:7460`` for IPv6) as its host and port."""
    host, sep, port = listen.rpartition(":")
    if not sep or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise ListenRefused(f"udp_listen {listen!r} is not HOST:PORT")
    return host.strip("[]") or "127.0.0.1", int(port)


@dataclass(frozen=True)
class Senders:
    """Who may send samples: loopback always, and the networks named."""

    allowed: tuple[Network, ...] = ()

    @classmethod
    def parse(cls, addresses: Sequence[str]) -> Senders:
        try:
            networks = tuple(ipaddress.ip_network(a.strip(), strict=False) for a in addresses)
        except ValueError as exc:
            raise ListenRefused(f"udp_allow: {exc}") from None
        for network in networks:
            if network.prefixlen == 0:  # 0.0.0.0/0, ::/0: no sender named at all
                raise ListenRefused(f"udp_allow {network} is every address: name the tracker's address")
        return cls(networks)

    def allows(self, host: str) -> bool:
        try:
            address = ipaddress.ip_address(host.split("%", 1)[0])
        except ValueError:
            return False
        if isinstance(address, ipaddress.IPv6Address) and address.ipv4_mapped is not None:
            address = address.ipv4_mapped
        return any(address in network for network in (*LOOPBACK, *self.allowed))


def check_listen(listen: str, allow: Sequence[str]) -> Senders:
    """The senders to take samples from; refused (one line) for a bind beyond loopback that names
    none: any machine on the network could otherwise steer the hand the robot follows."""
    host, _ = split_listen(listen)
    senders = Senders.parse(allow)
    if not is_loopback_host(host) and not senders.allowed:
        raise ListenRefused(
            f"refusing to start: udp_listen {listen} is beyond loopback and no sender is named; give the"
            " tracker's address with --udp-allow ADDRESS[/PREFIX] (repeatable), or listen on 127.0.0.1"
        )
    return senders


class UdpJsonSource:
    """Receives datagrams on ``listen``; ``samples`` yields a ``TrackerSample`` or a ``BadSample`` each."""

    def __init__(
        self, listen: str, session_id: str = "live", senders: Senders | None = None, poll_s: float = 0.05
    ) -> None:
        host, port = split_listen(listen)
        self.session_id = session_id
        self.senders = senders if senders is not None else check_listen(listen, ())
        family, kind, proto, _, address = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)[0]
        self._sock = socket.socket(family, kind, proto)
        self._sock.bind(address)
        self._sock.settimeout(poll_s)
        self._linux = sys.platform == "linux"
        if self._linux:
            self._sock.setsockopt(socket.SOL_SOCKET, SO_RXQ_OVFL, 1)
            self._sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
        self.kernel_drops: int | None = 0 if self._linux else None
        self.address = self._sock.getsockname()
        self._buffer = bytearray(MAX_DATAGRAM_BYTES + 1)
        self._ancillary = socket.CMSG_SPACE(_DROPS.size) + socket.CMSG_SPACE(_TIMESPEC.size)

    def _receive(self) -> tuple[bytes, int, str, float]:
        """The datagram (cut at ``MAX_DATAGRAM_BYTES + 1``), its real length, its sender's address
        and when it arrived (``time.monotonic``'s clock)."""
        size, ancdata, _, sender = self._sock.recvmsg_into([self._buffer], self._ancillary, socket.MSG_TRUNC)
        now_mono, now_real = time.monotonic(), time.time()
        arrived = now_mono
        for level, kind, data in ancdata:
            if level != socket.SOL_SOCKET:
                continue
            if kind == SO_RXQ_OVFL and len(data) >= _DROPS.size:
                (self.kernel_drops,) = _DROPS.unpack_from(data)
            elif kind == SO_TIMESTAMPNS and len(data) >= _TIMESPEC.size:
                sec, nsec = _TIMESPEC.unpack_from(data)
                arrived = now_mono - min(max(now_real - (sec + nsec * 1e-9), 0.0), 60.0)  # its age, bounded
        return bytes(self._buffer[: min(size, len(self._buffer))]), size, str(sender[0]), arrived

    def status(self) -> dict[str, int]:
        """The datagrams the kernel dropped on a full queue, where the platform reports them."""
        return {} if self.kernel_drops is None else {"kernel_drops": self.kernel_drops}

    def samples(self) -> Iterator[Reading | None]:
        """A reading (a sample or a bad one), or None when nothing arrived within the poll period."""
        while True:
            try:
                data, size, sender, arrived = self._receive()
            except TimeoutError:
                yield None
                continue
            item: TrackerSample | ValueError
            if not self.senders.allows(sender):
                item = BadSample(Rejection.SENDER_REFUSED, f"a datagram from {sender}, not an allowed sender")
            elif size > MAX_DATAGRAM_BYTES:
                item = BadSample(Rejection.TOO_LARGE, f"{size} bytes, at most {MAX_DATAGRAM_BYTES}")
            else:
                try:
                    item = sample_from_datagram(data)
                except BadSample as bad:
                    item = bad
            yield Reading(item, arrived)

    def close(self) -> None:
        self._sock.close()
