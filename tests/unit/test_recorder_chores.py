"""The recorder's chores: when it flushes, sweeps and gives memory back (times passed in)."""

import pytest

from services.recorder.chores import Chores

pytestmark = pytest.mark.unit


def test_sweeps_come_once_a_second_or_four_times_per_idle_limit() -> None:
    chores = Chores(flush_s=0.0, trial_idle_s=30.0, last_flush=0.0)
    assert chores.sweep_due(100.0)
    assert not chores.sweep_due(100.9)
    assert chores.sweep_due(101.0)
    quick = Chores(flush_s=0.0, trial_idle_s=2.0, last_flush=0.0)  # 2 s idle limit: every 0.5 s
    assert quick.sweep_due(10.0) and not quick.sweep_due(10.4) and quick.sweep_due(10.5)


def test_freed_memory_is_given_back_once_per_sweep_that_follows_a_release() -> None:
    chores = Chores(flush_s=0.0, trial_idle_s=30.0, last_flush=0.0)
    assert not chores.free_due()
    chores.freed = True
    assert chores.free_due()
    assert not chores.free_due()


def test_flushes_come_every_flush_s_and_never_when_every_message_is_flushed() -> None:
    chores = Chores(flush_s=1.0, trial_idle_s=30.0, last_flush=5.0)
    assert not chores.flush_due(5.5)
    assert chores.flush_due(6.0)
    assert not chores.flush_due(6.9)
    assert chores.flush_due(7.0)
    per_message = Chores(flush_s=0.0, trial_idle_s=30.0, last_flush=0.0)
    assert not per_message.flush_due(1e9)
