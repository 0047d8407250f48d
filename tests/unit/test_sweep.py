"""The sweep's pure parts: task keys, the store, the tables."""

from __future__ import annotations

from pathlib import Path

import pytest

from services.evaluation.sweep.store import ResultStore, code_version
from services.evaluation.sweep.summary import means, runs_table, summary_rows
from services.evaluation.sweep.tasks import SweepTask
from tests.conftest import wait_until

pytestmark = pytest.mark.unit


def task(**changes: object) -> SweepTask:
    base: dict[str, object] = dict(
        setting=(("r", "0.1"),), session="s", session_sha256="a" * 64, strategy="STD", mode="complete"
    )
    return SweepTask(**{**base, **changes})  # type: ignore[arg-type]


def test_a_tasks_key_follows_the_code_the_flags_and_the_sessions_content_not_its_name() -> None:
    key = task().key("v1")
    assert task().key("v1") == key
    assert task(session="renamed").key("v1") == key  # the same frames under another name
    for other in (
        task().key("v2"),
        task(session_sha256="b" * 64).key("v1"),
        task(setting=(("r", "0.2"),)).key("v1"),
        task(strategy="STG").key("v1"),
        task(mode="preempt").key("v1"),
    ):
        assert other != key


def test_the_code_version_is_a_hash_of_the_sources(tmp_path: Path) -> None:
    (tmp_path / "services").mkdir()
    (tmp_path / "services" / "a.py").write_text("x = 1\n")
    before = code_version.__wrapped__(tmp_path)
    (tmp_path / "services" / "a.py").write_text("x = 2\n")
    assert code_version.__wrapped__(tmp_path) != before
    assert len(code_version()) == 16


def test_the_store_keeps_a_whole_result_or_none(tmp_path: Path) -> None:
    store = ResultStore(tmp_path / "store")
    assert store.get("k") is None and "k" not in store
    store.put("k", {"records": [1, 2]})
    assert store.get("k") == {"records": [1, 2]} and "k" in store
    (tmp_path / "store" / "torn.json").write_text('{"records": [1,')  # not written by put
    assert store.get("torn") is None
    assert not list((tmp_path / "store").glob(".*.part"))


def record(setting: str, strategy: str, trial: int, td: float | None) -> dict[str, object]:
    return {
        "setting": setting,
        "set_r": setting.removeprefix("r="),
        "session": "s",
        "trial": trial,
        "strategy": strategy,
        "executor_mode": "complete",
        "Td": td,
        "Tr": 1.0,
        "Dr": None,
        "SPd": None,
        "SPr": None,
        "Dh": 0.5,
        "min_clearance_m": 0.3 + trial,
        "wrong_commits": trial,
        "timeline": [{"t": 0.0}],
        "segments": [],
        "fallbacks": {},
    }


def test_the_means_are_over_the_trials_that_have_each_metric() -> None:
    records = [
        record("r=0.1", "STD", 0, 2.0),
        record("r=0.1", "STD", 1, None),
        record("r=0.1", "STD", 2, 4.0),
    ]
    (entry,) = means(records, [(("r", "0.1"),)], ["STD"], ["complete"])
    assert entry["setting"] == {"r": "0.1"} and entry["trials"] == 3
    assert entry["Td"] == 3.0 and entry["Td_trials"] == 2 and entry["Td_sd"] == pytest.approx(2**0.5)
    assert entry["min_clearance_m"] == pytest.approx(0.3) and entry["wrong_commit_trials"] == 2
    assert summary_rows([entry])[1][:5] == ["r=0.1", "STD", "complete", "3", "3.00"]
    table = runs_table(records)
    assert table.height == 3 and table["timeline"][0] == '[{"t": 0.0}]'  # nested fields as JSON text


def test_a_stored_result_takes_the_names_of_the_sweep_that_reads_it() -> None:
    trial = {"trial": 3, "from_point": 2, "to_point": 11, "metrics": {"Td": 1.5}}
    row = task(session="renamed", setting=(("r", "0.1"), ("window", "2.0"))).row(trial)
    assert row == {
        "setting": "r=0.1 window=2.0",
        "set_r": "0.1",
        "set_window": "2.0",
        "session": "renamed",
        "trial": 3,
        "from_point": 2,
        "to_point": 11,
        "strategy": "STD",
        "executor_mode": "complete",
        "Td": 1.5,
    }


def test_a_held_pool_serves_every_run_and_one_whose_workers_died_is_replaced(tmp_path: Path) -> None:
    """Inside ``held()`` the runs share one pool of workers (their caches with it); a pool whose
    workers died between two runs is not reused broken: the next run gets a new one."""
    import os
    import signal

    from services.evaluation.sweep.backends import Failure, LocalBackend

    backend = LocalBackend(workers=2)
    work = [(task(), tmp_path / "missing.mcap")]  # fails at once in its worker: no session there
    outcomes = []
    with backend.held():
        outcomes += list(backend.run(work, "v"))
        pool = backend._pool
        assert pool is not None
        outcomes += list(backend.run(work, "v"))
        assert backend._pool is pool
        for process in list(pool._processes.values()):
            assert process.pid is not None
            os.kill(process.pid, signal.SIGKILL)
        wait_until(lambda: bool(pool._broken), 10, "the pool to see its workers gone")
        outcomes += list(backend.run(work, "v"))
        assert backend._pool is not None and backend._pool is not pool
    assert backend._pool is None  # shut down with the block
    assert len(outcomes) == 3
    for _, outcome in outcomes:
        assert isinstance(outcome, Failure) and "missing.mcap" in outcome.error, outcome
