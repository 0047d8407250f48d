"""Start the real processes (router + services) for benchmarks, evaluations and tests.

Each process is ``python -m services.cli serve <service> ...``, its output kept in a log file;
``stop`` sends SIGTERM (what supervisord does) and waits for a clean exit.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
from pathlib import Path
from types import TracebackType

REPO = Path(__file__).resolve().parents[1]
HAPTICFLOW = [sys.executable, "-m", "services.cli"]


def free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


class Stack:
    """A set of service processes sharing one log folder."""

    def __init__(self, log_dir: Path) -> None:
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.procs: dict[str, subprocess.Popen[bytes]] = {}

    def start(self, name: str, service: str, *args: str) -> subprocess.Popen[bytes]:
        log = open(self.log_dir / f"{name}.log", "wb")
        proc = subprocess.Popen(
            [*HAPTICFLOW, "serve", service, *args],
            stdout=log,
            stderr=subprocess.STDOUT,
            cwd=REPO,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
        log.close()
        self.procs[name] = proc
        return proc

    def start_pipeline(self, endpoint: str, recording: Path, recorder_args: tuple[str, ...] = ()) -> None:
        """Router, predictor, selector, executor and a recorder writing ``recording``."""
        self.start("router", "router", "--listen", endpoint)
        for service in ("predictor", "selector", "executor"):
            self.start(service, service, "--connect", endpoint)
        self.start(
            "recorder", "recorder", "--connect", endpoint, "--out-file", str(recording), *recorder_args
        )

    def log(self, name: str) -> str:
        return (self.log_dir / f"{name}.log").read_text(errors="replace")

    def stop(self, name: str, timeout: float = 10.0) -> int:
        """SIGTERM and wait; a process that does not stop in time has its threads' stacks written
        to its log (SIGUSR1, see ``services.cli``), is killed, and reported with that log's end."""
        proc = self.procs[name]
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
        try:
            return proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGUSR1)
            try:
                proc.wait(1.0)  # a stack dump takes milliseconds; it does not stop the process
            except subprocess.TimeoutExpired:
                pass
            proc.kill()
            proc.wait()
            tail = self.log(name)[-6000:]
            raise RuntimeError(
                f"{name} did not stop within {timeout} s of SIGTERM; its log ends:\n{tail}"
            ) from None

    def stop_all(self) -> None:
        for name in reversed(list(self.procs)):
            try:
                self.stop(name)
            except RuntimeError:
                pass

    def __enter__(self) -> Stack:
        return self

    def __exit__(self, *exc: type[BaseException] | BaseException | TracebackType | None) -> None:
        self.stop_all()
