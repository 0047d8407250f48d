"""The Ray instance ``--backend ray`` starts (no ``--address``) listens on loopback only, and keeps its
files in this user's private folder.

Checked from outside Ray: the sockets are read with ``ss`` (iproute2) and tied to processes by the
pids it reports. The instance's processes are the driver's descendants in ``/proc`` and every
process with a file open in the instance's session folder (Ray's daemons, whoever their parent).
The driver is a child process running ``RayBackend().held()`` with a task on each CPU inside.
"""

from __future__ import annotations

import os
import shutil
import signal
import stat
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from services.stack import REPO
from tests.conftest import wait_until
from tests.security.sockets import descendants, listeners, on_loopback

pytestmark = [
    pytest.mark.security,
    pytest.mark.xdist_group("ray"),  # beside tests/integration/test_sweep.py's: one Ray at a time
    pytest.mark.skipif(shutil.which("ss") is None, reason="ss (iproute2) reads the sockets"),
]
START_S = 120  # a Ray start and a task per CPU on a loaded 2-core machine (~5 s when idle)
# The driver: the backend's own start of Ray, a task on each CPU (a worker and its server each),
# then held until its stdin closes. It prints the session folder and the workers' pids.
DRIVER = """
import os, sys
from services.evaluation.sweep.backends import RayBackend

with RayBackend().held():
    import ray  # after held(): it sets what Ray reads on its import

    @ray.remote(num_cpus=1)
    def pid():
        return os.getpid()

    workers = set(ray.get([pid.remote() for _ in range(int(ray.cluster_resources()["CPU"]))]))
    print("session", ray._private.worker._global_node.get_session_dir_path(), flush=True)
    print("workers", *sorted(workers), flush=True)
    sys.stdin.read()
"""


def holding(folder: Path) -> set[int]:
    """Every process with a file (a log, a socket's path) open under ``folder``, or it in its command."""
    inside = str(folder)
    found = set()
    for proc in Path("/proc").glob("[0-9]*"):
        try:
            if inside in proc.joinpath("cmdline").read_bytes().decode(errors="replace"):
                found.add(int(proc.name))
                continue
            if any(os.readlink(fd).startswith(inside) for fd in proc.joinpath("fd").iterdir()):
                found.add(int(proc.name))
        except OSError:  # gone meanwhile
            continue
    return found


def name_of(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/comm").read_text().strip()
    except OSError:
        return "?"


def alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


class Driver:
    """The driver's process and what it printed."""

    def __init__(self, log: Path) -> None:
        self.log = log
        self.proc = subprocess.Popen(
            [sys.executable, "-c", DRIVER],
            cwd=REPO,
            stdin=subprocess.PIPE,
            stdout=open(log, "wb"),
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )

    def said(self, key: str) -> list[str] | None:
        for line in self.log.read_text(errors="replace").splitlines():
            if line.startswith(f"{key} "):
                return line.split()[1:]
        return None

    def ready(self) -> bool:
        assert self.proc.poll() is None, self.log.read_text(errors="replace")[-3000:]
        return self.said("workers") is not None

    def stop(self, ray_pids: set[int]) -> None:
        """Its stdin closed: it leaves ``held()``, which stops Ray; whatever is left is killed."""
        if self.proc.stdin is not None:
            self.proc.stdin.close()
        try:
            self.proc.wait(60)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(10)
        try:
            wait_until(lambda: not any(alive(p) for p in ray_pids), 30, "Ray's processes to end")
        finally:
            for pid in filter(alive, ray_pids):
                os.kill(pid, signal.SIGKILL)


@pytest.fixture
def driver(tmp_path: Path) -> Iterator[tuple[Driver, set[int]]]:
    up = Driver(tmp_path / "driver.log")
    ray_pids: set[int] = set()  # filled by the test, for the cleanup
    try:
        yield up, ray_pids
    finally:
        up.stop(ray_pids)


def test_a_ray_instance_of_the_backend_listens_on_loopback_in_a_private_folder(
    driver: tuple[Driver, set[int]],
) -> None:
    up, ray_pids = driver
    started = time.monotonic()
    wait_until(up.ready, START_S, "the driver to start Ray and run a task per CPU", interval=0.1)
    session = Path((up.said("session") or ["?"])[0])
    workers = {int(p) for p in up.said("workers") or []}
    ray_pids |= descendants(up.proc.pid) | holding(session)
    names = {name_of(p) for p in ray_pids}
    assert {"gcs_server", "raylet"} <= names and workers <= ray_pids, (names, workers)

    def servers_up() -> bool:  # the driver's, the GCS's, the raylet's (2) and each worker's
        ports = [pid for _, _, pid in listeners(ray_pids)]
        by_name = [name_of(p) for p in ports]
        return (
            up.proc.pid in ports
            and workers <= set(ports)
            and "gcs_server" in by_name
            and by_name.count("raylet") >= 2
        )

    wait_until(servers_up, 30, "the Ray servers to listen", interval=0.1)
    sockets = listeners(ray_pids)
    off = [(proto, address, pid, name_of(pid)) for proto, address, pid in sockets if not on_loopback(address)]
    assert off == [], off

    folder = session.parent.parent  # <private folder>/ray/session_…
    assert folder == Path(tempfile.gettempdir()) / f"hf-ray-{os.getuid()}", session
    assert session.resolve() == session, session  # no link on the way
    info = folder.lstat()
    assert stat.S_ISDIR(info.st_mode) and not stat.S_ISLNK(info.st_mode), folder
    assert info.st_uid == os.getuid(), (folder, info.st_uid)
    assert stat.S_IMODE(info.st_mode) == 0o700, (folder, oct(info.st_mode))
    print(
        f"{len(ray_pids)} Ray processes in {time.monotonic() - started:.1f} s, listening:",
        sorted((proto, address, name_of(pid)) for proto, address, pid in sockets),
    )
