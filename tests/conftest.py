"""Shared test helpers: free loopback ports, condition waits, and the real processes."""

from __future__ import annotations

import time
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from services.stack import REPO, Stack, free_endpoint

SHARED_DATA = REPO.parent / "shared" / "data"


def free_port() -> int:
    return int(free_endpoint().rsplit(":", 1)[1])


def wait_until(condition: Callable[[], bool], timeout: float, what: str, interval: float = 0.02) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(interval)


def unique_cell() -> str:
    return "t" + uuid.uuid4().hex[:10]


@pytest.fixture
def endpoint() -> str:
    return free_endpoint()


@contextmanager
def processes(tmp_path: Path) -> Iterator[Stack]:
    with Stack(tmp_path) as stack:
        yield stack
