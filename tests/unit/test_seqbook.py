"""The recorder's seq tallies per key and publisher (``services/recorder/seqbook.py``)."""

from __future__ import annotations

import pytest

from services.recorder.seqbook import SeqBook
from services.runtime.seq import MAX_SEQ_JUMP, TAKEOVER_S

pytestmark = pytest.mark.unit

K = "hri/c/tracker/frame"
FRAME = 1 / 34


def test_gaps_jumps_and_restarts_are_counted_per_publisher() -> None:
    book = SeqBook()
    t = 0.0
    for seq in (0, 1, 2, 5, 6):  # 3 and 4 lost
        book.add(K, "A/1", seq, t)
        t += FRAME
    book.add(K, "A/1", 2**64 - 1, t)  # a jump: the line stays at 6
    book.add(K, None, 3, t)  # another publisher, below the live line
    book.add(K, "A/1", 7, t + FRAME)
    t += 1.0
    book.add(K, "B/1", 0, t)  # a restarted publisher, once A fell silent
    book.add(K, "B/1", 2, t + FRAME)
    tallies = book.tallies()
    a, anon, b = tallies[(K, "A/1")], tallies[(K, None)], tallies[(K, "B/1")]
    assert (a.messages, a.gaps, a.jumps, a.restarts) == (7, 2, 1, 0)
    assert (anon.messages, anon.back) == (1, 1)
    assert (b.messages, b.gaps, b.restarts) == (2, 1, 1)
    status = book.status()
    assert status["seq_gaps"] == 3 and status["seq_jumps"] == 1 and status["seq_restarts"] == 1
    assert status["seq_messages"] == 10 and status["seq_publishers"] == 3
    assert status[f"seq {K} A/1"] == "gaps 2 jumps 1 back 0 other 0 restarts 0"
    assert f"seq {K} anonymous" in status


def test_a_jump_does_not_hide_the_real_streams_gaps() -> None:
    book = SeqBook()
    book.add(K, "A/1", 10, 0.0)
    book.add(K, "A/1", 10 + MAX_SEQ_JUMP + 1, 0.01)
    book.add(K, "A/1", 12, 0.02)
    assert book.totals["gaps"] == 1 and book.totals["jumps"] == 1


def test_the_tallies_are_bounded_and_the_totals_kept() -> None:
    book = SeqBook(max_tallies=8)
    for k in range(100):
        book.add(f"hri/c{k}/tracker/frame", f"p{k}/1", 0, k * TAKEOVER_S)
    assert len(book.tallies()) == 8 and book.totals["messages"] == 100
