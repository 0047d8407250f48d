"""The live UDP source beyond loopback takes samples only from the senders it was told of.

A network namespace plays the tracker's machine, joined to the root namespace by a veth pair:
the bridge (root side) listens on the veth's address with ``--udp-allow`` naming one of the
namespace's two addresses. Five samples from the allowed address become five frames; five from
the other are dropped and counted (``sender_refused``) — before, all ten became frames.
"""

from __future__ import annotations

import os
import random
import subprocess
import sys
import textwrap
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

from schemas import keys
from schemas.codec import decode
from schemas.messages import ServiceStatus
from services.runtime import open_session
from tests.conftest import free_port, processes, wait_until

# both files draw a random 10.200-254.x subnet in the root namespace: one at a time under xdist
pytestmark = [pytest.mark.netns, pytest.mark.xdist_group("netns")]
CELL = "udpsenders"


def ip(*args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["ip", *args], capture_output=True, text=True, check=check, timeout=20)


@pytest.fixture
def tracker_host() -> Iterator[tuple[str, str, str, str]]:
    """(namespace, the root side's address, the allowed sender's, another sender's)."""
    if os.geteuid() != 0:
        pytest.skip("network namespaces need root")
    tag = uuid.uuid4().hex[:6]
    ns, dev = f"hfU{tag}", f"hfu{tag}"
    n, m = random.randint(200, 254), random.randint(0, 254)
    root, allowed, other = f"10.{n}.{m}.1", f"10.{n}.{m}.2", f"10.{n}.{m}.3"
    try:
        ip("netns", "add", ns)
        ip("link", "add", dev, "type", "veth", "peer", "name", dev + "p")
        ip("link", "set", dev + "p", "netns", ns)
        ip("addr", "add", f"{root}/29", "dev", dev)
        ip("link", "set", dev, "up")
        for address in (allowed, other):
            ip("netns", "exec", ns, "ip", "addr", "add", f"{address}/29", "dev", dev + "p")
        ip("netns", "exec", ns, "ip", "link", "set", dev + "p", "up")
    except (subprocess.CalledProcessError, OSError) as err:
        ip("netns", "del", ns, check=False)
        ip("link", "del", dev, check=False)
        detail = err.stderr.strip() if isinstance(err, subprocess.CalledProcessError) else str(err)
        pytest.skip(f"cannot set up network namespaces ({detail})")
    try:
        yield ns, root, allowed, other
    finally:
        ip("netns", "del", ns, check=False)
        ip("link", "del", dev, check=False)


SENDER = textwrap.dedent(
    """
    import json, socket, sys, time
    source, target, port, first = sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4])
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as udp:
        udp.bind((source, 0))
        for k in range(5):
            udp.sendto(json.dumps({"t": first + k * 0.03, "hand": [0.1, 0.2, 0.3]}).encode(), (target, port))
            time.sleep(0.03)
    """
)


def test_only_the_named_sender_steers_the_hand(
    tmp_path: Path, endpoint: str, tracker_host: tuple[str, str, str, str]
) -> None:
    ns, root, allowed, other = tracker_host
    port = free_port()
    with processes(tmp_path) as procs:
        procs.start("router", "router", "--listen", endpoint)
        procs.start(
            "bridge", "tracker_bridge", "--connect", endpoint, "--source", "udp", "--cell", CELL,
            "--udp-listen", f"{root}:{port}", "--udp-allow", allowed, "--wait-timeout-s", "0.2",
        )  # fmt: skip
        wait_until(lambda: "live source UdpJsonSource ready" in procs.log("bridge"), 60, "the live source")
        for source, first in ((other, 100.0), (allowed, 100.2)):
            ip("netns", "exec", ns, sys.executable, "-c", SENDER, source, root, str(port), str(first))
        with open_session("client", [endpoint]) as session:

            def status() -> ServiceStatus:
                [reply] = list(session.get(keys.status_key(CELL, "tracker_bridge"), timeout=5))
                assert reply.ok is not None
                return decode(reply.ok.payload.to_bytes(), ServiceStatus)

            wait_until(lambda: status().extra.get("frames_published") == 5, 15, "the allowed sender's frames")
            wait_until(lambda: status().rejected.get("sender_refused") == 5, 10, "five refused datagrams")
            assert sum(status().rejected.values()) == 5, status().rejected
    assert f"a datagram from {other}, not an allowed sender" in procs.log("bridge")
