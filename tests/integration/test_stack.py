"""The process harness: a service asked for its stacks (SIGUSR1) writes them and runs on."""

from __future__ import annotations

import signal
from pathlib import Path

import pytest

from tests.conftest import processes, wait_until

pytestmark = pytest.mark.integration


def test_a_service_writes_every_threads_stack_on_sigusr1_and_runs_on(tmp_path: Path, endpoint: str) -> None:
    with processes(tmp_path) as procs:
        router = procs.start("router", "router", "--listen", endpoint)
        wait_until(lambda: "settings" in procs.log("router"), 60, "the router's settings line", interval=0.1)
        router.send_signal(signal.SIGUSR1)
        wait_until(lambda: "most recent call first" in procs.log("router"), 10, "a stack dump")
        assert router.poll() is None, "the dump stopped the process"
        assert procs.stop("router") == 0
    log = procs.log("router")
    assert "Current thread" in log or "Thread 0x" in log, log[-2000:]
