"""Where a sweep's tasks run: ``local`` (this machine's worker processes) or ``ray`` (a Ray cluster).

Either way a worker process keeps the chain of cores it built for the tasks that follow
(``inprocess``'s per-process cache), and each result comes back as it finishes. On Ray every task
is a Ray task (one CPU each; a task lost with its node is run again, up to ``RAY_RETRIES`` times);
the sessions go through Ray's object store, so a node needs the project installed, not the files.
Inside ``held()`` the workers (or the connection to Ray) last across ``run`` calls, so a caller
running batch after batch (``hapticflow tune``) pays their start once.
"""

from __future__ import annotations

import logging
import os
import socket
import tempfile
import traceback
from collections.abc import Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import AbstractContextManager, contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, Protocol

from pydantic import ValidationError

from services.evaluation.sweep.store import code_version
from services.evaluation.sweep.tasks import SweepTask, TaskResult, run_task

BackendName = Literal["local", "ray"]
BACKENDS: tuple[BackendName, ...] = ("local", "ray")
RAY_RETRIES = 3  # a task whose node dies is run again on another (Ray's max_retries)
LOCAL_ATTEMPTS = 3  # a task in a pool whose worker died is run again, up to this many times in all


@dataclass(frozen=True)
class Failure:
    error: str  # one line: the exception and where it was raised


Outcome = tuple[SweepTask, TaskResult | Failure]


class Backend(Protocol):
    name: str

    def run(self, tasks: Sequence[tuple[SweepTask, Path]], version: str) -> Iterator[Outcome]: ...

    def held(self) -> AbstractContextManager[None]: ...


def _worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def _one_line(exc: BaseException) -> str:
    """The exception in one line: a settings error names the setting, what it wants and the value."""
    if isinstance(exc, ValidationError):
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first["loc"])
        return f"ValidationError: {exc.title}.{where}: {first['msg']} (got {first.get('input')!r})"
    frames = traceback.extract_tb(exc.__traceback__)
    at = f" ({Path(frames[-1].filename).name}:{frames[-1].lineno})" if frames else ""
    lines = [line for line in str(exc).strip().splitlines() if line.strip()]
    return f"{type(exc).__name__}: {lines[0] if lines else ''}{at}"


def _local_task(task: SweepTask, path: Path) -> TaskResult:
    return run_task(task, path, _worker_name())


class LocalBackend:
    name = "local"

    def __init__(self, workers: int | None = None) -> None:
        self.workers = max(1, workers or os.cpu_count() or 1)
        self._pool: ProcessPoolExecutor | None = None
        self._holders = 0

    @contextmanager
    def held(self) -> Iterator[None]:
        """One pool of workers for every ``run`` inside the block (shut down as it ends)."""
        self._holders += 1
        try:
            yield
        finally:
            self._holders -= 1
            if not self._holders:
                self._drop_pool()

    def _drop_pool(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def run(self, tasks: Sequence[tuple[SweepTask, Path]], version: str) -> Iterator[Outcome]:
        """As each finishes. A worker that dies (a crash, the OOM killer) breaks the pool and every
        task then waiting in it: those run again in a new pool, each up to ``LOCAL_ATTEMPTS`` times,
        so one death does not fail the rest of the sweep."""
        attempts: dict[SweepTask, int] = {}
        todo = list(tasks)
        with self.held():
            while todo:
                reused = self._pool is not None
                if self._pool is None:  # held for later runs too: every worker, else no idle one
                    size = self.workers if self._holders > 1 else min(self.workers, len(todo))
                    self._pool = ProcessPoolExecutor(size)
                try:
                    pending: dict[Future[TaskResult], tuple[SweepTask, Path]] = {
                        self._pool.submit(_local_task, task, path): (task, path) for task, path in todo
                    }
                except BrokenProcessPool:  # a held pool's worker died between runs: a new pool
                    self._drop_pool()
                    if reused:
                        continue
                    raise
                todo = []
                broken = False
                try:
                    while pending:
                        done, _ = wait(pending, return_when=FIRST_COMPLETED)
                        for future in done:
                            task, path = pending.pop(future)
                            try:
                                yield task, future.result()
                            except BrokenProcessPool:  # this task's worker, or another's, died
                                broken = True
                                attempts[task] = attempts.get(task, 0) + 1
                                if attempts[task] < LOCAL_ATTEMPTS:
                                    todo.append((task, path))
                                else:
                                    yield (
                                        task,
                                        Failure(
                                            f"its worker died {attempts[task]} times (BrokenProcessPool)"
                                        ),
                                    )
                            except Exception as exc:  # the task's own: listed, the sweep goes on
                                yield task, Failure(_one_line(exc))
                finally:  # broken, or a consumer that stopped early: no task left running or queued
                    if broken or pending:
                        self._drop_pool()


def _session_file(sha256: str, content: bytes) -> Path:
    """The session a task names, written once per node from the bytes the driver put in Ray."""
    folder = Path(tempfile.gettempdir()) / "hapticflow-sweep-sessions"
    folder.mkdir(exist_ok=True)
    path = folder / f"{sha256}.mcap"
    if not path.exists():
        partial = path.with_name(f".{path.name}.{os.getpid()}.part")
        partial.write_bytes(content)
        os.replace(partial, path)
    return path


def _ray_task(task: SweepTask, content: bytes, version: str) -> TaskResult:
    mine = code_version()
    if mine != version:  # a node with other code would give other results under the same key
        raise RuntimeError(f"this node runs code {mine}, the driver {version}: install the same commit")
    return run_task(task, _session_file(task.session_sha256, content), _worker_name())


class RayBackend:
    name = "ray"

    def __init__(self, address: str | None = None) -> None:
        # None: a local Ray instance of this machine's cores; "auto": the cluster `ray start` joined
        self.address = address

    @contextmanager
    def held(self) -> Iterator[None]:
        """Connected to Ray for the block (a Ray instance of this machine started for it, and
        stopped after, unless one is already up)."""
        import ray

        started_here = not ray.is_initialized()
        if started_here:
            try:
                ray.init(
                    address=self.address,
                    include_dashboard=False,
                    log_to_driver=False,
                    logging_level=logging.WARNING,
                )
            except ConnectionError as exc:
                raise RuntimeError(
                    f"no Ray cluster at {self.address!r} ({exc}): start one with `ray start --head`, or"
                    " leave --address out for a Ray instance of this machine"
                ) from None
        try:
            yield
        finally:
            if started_here:
                ray.shutdown()

    def run(self, tasks: Sequence[tuple[SweepTask, Path]], version: str) -> Iterator[Outcome]:
        if not tasks:  # everything came from the store: no cluster needed
            return
        import ray

        with self.held():
            remote = ray.remote(num_cpus=1, max_retries=RAY_RETRIES)(_ray_task)
            contents: dict[str, Any] = {}
            pending: dict[Any, SweepTask] = {}
            for task, path in tasks:
                if task.session_sha256 not in contents:
                    contents[task.session_sha256] = ray.put(path.read_bytes())
                pending[remote.remote(task, contents[task.session_sha256], version)] = task
            while pending:
                done, _ = ray.wait(list(pending), num_returns=1)
                for ref in done:
                    task = pending.pop(ref)
                    try:
                        yield task, ray.get(ref)
                    except Exception as exc:  # RayTaskError (the task's own), or its node lost for good
                        cause = getattr(exc, "cause", None)
                        yield (
                            task,
                            Failure(_one_line(cause) if isinstance(cause, BaseException) else _one_line(exc)),
                        )


def backend(name: BackendName, workers: int | None = None, address: str | None = None) -> Backend:
    if name == "ray":
        return RayBackend(address)
    if address is not None:
        raise ValueError("--address is for --backend ray")
    return LocalBackend(workers)
