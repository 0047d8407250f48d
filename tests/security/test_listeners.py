"""`make up` opens no listener off loopback: every process it starts, and the watch command it prints;
nor does the live UDP source, which refuses a bind beyond loopback that names no sender.

Checked from outside the project's code: the sockets are read with ``ss`` (iproute2) and tied to
processes by the pids it reports; the processes are the descendants of ``make`` in ``/proc``.
Each profile's `make up` runs on a free port; the watch command is run as printed.
"""

from __future__ import annotations

import os
import shlex
import shutil
import signal
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from services.runtime.session import open_session
from services.stack import HAPTICFLOW, REPO, free_endpoint
from tests.conftest import free_port, processes, wait_until
from tests.security.sockets import descendants, listeners, on_loopback

pytestmark = [
    pytest.mark.security,
    pytest.mark.xdist_group("make_up"),  # each `make up` writes this checkout's run/: one at a time
    pytest.mark.skipif(shutil.which("ss") is None, reason="ss (iproute2) reads the sockets"),
    pytest.mark.skipif(shutil.which("make") is None, reason="make runs `make up`"),
]
SERVICES = {"tracker_bridge", "predictor", "selector", "executor", "recorder"}


def command_of(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()[:160]
    except OSError:
        return "?"


@pytest.fixture
def no_other_make_up() -> None:
    for pidfile in ("run/supervisord.pid", "run/supervisord-secure.pid"):
        path = REPO / pidfile
        if path.exists() and Path(f"/proc/{path.read_text().strip()}").exists():
            pytest.skip(f"a `make up` of this checkout is running ({pidfile}); its run/ files are shared")


class MakeUp:
    """`make up` in its own process group; stopped with SIGTERM as Ctrl-C would."""

    def __init__(self, profile: str, endpoint: str, log: Path) -> None:
        self.log = log
        self.proc = subprocess.Popen(
            ["make", "--no-print-directory", "up", f"PROFILE={profile}", f"HF_ENDPOINT={endpoint}"],
            cwd=REPO,
            stdout=open(log, "wb"),
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )

    def watch_command(self) -> list[str]:
        wait_until(lambda: "watch: " in self.log.read_text(), 120, "`make up` to print its watch command")
        line = next(x for x in self.log.read_text().splitlines() if x.startswith("watch: "))
        return shlex.split(line.removeprefix("watch: "))

    def stop(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(10)


def services_alive(profile: str, endpoint: str) -> set[str]:
    alive: set[str] = set()
    try:
        session = open_session(profile, [endpoint], retry_s=0)
    except zenoh.ZError:  # the router is not up yet
        return alive
    with session:
        for reply in session.liveliness().get("hri/*/alive/*", timeout=2):
            if reply.ok is not None:
                alive.add(str(reply.ok.key_expr).rsplit("/", 1)[-1])
    return alive


@pytest.fixture(params=["default", "secure"])
def make_up(
    request: pytest.FixtureRequest, tmp_path: Path, no_other_make_up: None
) -> Iterator[tuple[MakeUp, str, str]]:
    profile = str(request.param)
    if profile == "secure" and shutil.which("openssl") is None:
        pytest.skip("openssl is needed to make the certificates")
    endpoint = free_endpoint()
    observer = "client"
    if profile == "secure":
        endpoint, observer = endpoint.replace("tcp/", "tls/"), str(REPO / "run/secrets/observer.json5")
    recordings = REPO / "run" / "recordings"
    before = set(recordings.glob("*")) if recordings.exists() else set()
    up = MakeUp(profile, endpoint, tmp_path / "make-up.log")
    try:
        yield up, endpoint, observer
    finally:
        up.stop()
        for path in set(recordings.glob("*")) - before:  # what this run's recorder wrote
            path.unlink(missing_ok=True)


def test_make_up_and_its_watch_command_listen_on_loopback_only(
    make_up: tuple[MakeUp, str, str], tmp_path: Path
) -> None:
    up, endpoint, observer = make_up
    command = up.watch_command()
    assert "--mode" in command and command[command.index("--mode") + 1] == "client", command

    def alive() -> bool:
        assert up.proc.poll() is None, up.log.read_text()[-3000:]
        return SERVICES <= services_alive(observer, endpoint)

    wait_until(alive, 180, "every service of `make up` alive", interval=1.0)
    watch = subprocess.Popen(
        command, cwd=REPO, stdout=open(tmp_path / "watch.log", "wb"), stderr=subprocess.STDOUT
    )
    try:
        wait_until(lambda: (tmp_path / "watch.log").stat().st_size > 0, 30, "the watch command's first lines")
        pids = descendants(up.proc.pid) | {watch.pid}
        time.sleep(0.5)  # sockets a session opens after its first sample (none expected) show up too
        sockets = listeners(pids)
        # the router listens (on loopback); a port of every other process would be a listener too
        assert any(on_loopback(address) for _, address, _ in sockets), sockets
        off = [
            (proto, address, command_of(pid)) for proto, address, pid in sockets if not on_loopback(address)
        ]
        assert off == [], off
        print(f"{len(pids)} processes, listening: {sorted({(p, a) for p, a, _ in sockets})}")
    finally:
        watch.terminate()
        watch.wait(10)


def test_the_live_udp_source_binds_to_loopback_unless_told_its_senders(tmp_path: Path, endpoint: str) -> None:
    with processes(tmp_path) as procs:
        procs.start("router", "router", "--listen", endpoint)
        bridge = procs.start(
            "bridge", "tracker_bridge", "--connect", endpoint, "--source", "udp", "--wait-timeout-s", "0.2"
        )
        wait_until(lambda: "live source UdpJsonSource ready" in procs.log("bridge"), 60, "the live source")
        sockets = listeners(descendants(bridge.pid))
        assert [(p, a) for p, a, _ in sockets if p == "udp"] == [("udp", "127.0.0.1:7460")], sockets
        assert all(on_loopback(address) for _, address, _ in sockets), sockets
    for listen in ("0.0.0.0:7460", "[::]:7460", "192.0.2.1:7460", "tracker.example:7460"):
        refused = subprocess.run(
            [*HAPTICFLOW, "serve", "tracker_bridge", "--source", "udp", "--udp-listen", listen],
            cwd=REPO, capture_output=True, text=True, timeout=60,
        )  # fmt: skip
        lines = refused.stderr.strip().splitlines()
        assert refused.returncode == 2 and len(lines) == 1, refused.stderr
        assert f"udp_listen {listen} is beyond loopback" in lines[0] and "--udp-allow" in lines[0]


def test_the_web_view_serves_on_loopback_only_and_ends_on_sigterm_and_on_seconds(
    tmp_path: Path, endpoint: str
) -> None:
    grpc_port, web_port = free_port(), free_port()
    with processes(tmp_path) as procs:
        procs.start("router", "router", "--listen", endpoint)
        for ending in ("sigterm", "seconds"):
            log = tmp_path / f"view-{ending}.log"
            view = subprocess.Popen(
                [*HAPTICFLOW, "view", "--web", "--connect", endpoint, "--grpc-port", str(grpc_port),
                 "--web-port", str(web_port), *(["--seconds", "4"] if ending == "seconds" else [])],
                cwd=REPO, stdout=open(log, "wb"), stderr=subprocess.STDOUT, start_new_session=True,
            )  # fmt: skip
            try:
                wait_until(lambda: "following every cell live" in log.read_text(), 60, "the view to follow")  # noqa: B023
                pids = descendants(view.pid)
                sockets = listeners(pids)
                served = {address for proto, address, _ in sockets if proto == "tcp"}
                assert {f"127.0.0.1:{grpc_port}", f"127.0.0.1:{web_port}"} <= served, sockets
                assert all(on_loopback(address) for _, address, _ in sockets), sockets
                assert "WARNING" not in log.read_text() and f"http://127.0.0.1:{web_port}/" in log.read_text()
                if ending == "sigterm":
                    view.send_signal(signal.SIGTERM)
                assert view.wait(30) == 0, log.read_text()[-3000:]
                wait_until(lambda: not listeners(pids), 10, "the view's servers gone")  # noqa: B023
            finally:
                if view.poll() is None:
                    os.killpg(view.pid, signal.SIGKILL)
                    view.wait(10)


def test_serving_the_view_beyond_loopback_says_what_it_exposes() -> None:
    from services.viewer.servers import RerunServer, exposure

    assert exposure("127.0.0.1", 9876, 9090) is None and exposure("::1", 9876, None) is None
    warning = exposure("0.0.0.0", 9876, 9090)
    assert warning is not None and "0.0.0.0:9090" in warning and "0.0.0.0:9876" in warning
    assert "no password" in warning and "pushed" in warning
    assert RerunServer().bind == "127.0.0.1"  # the native viewer's too (rr.spawn's binds 0.0.0.0)
    assert RerunServer("0.0.0.0", 9876).url == "rerun+http://127.0.0.1:9876/proxy"
