"""``SeqGuard``: seq per key and publisher, jumps that do not poison the line, restarts by identity."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from schemas.timing import FRAME_PERIOD_S
from services.runtime.seq import MAX_SEQ_JUMP, RESYNC_FRAMES, RESYNC_S, TAKEOVER_S, SeqGuard, Verdict

pytestmark = pytest.mark.unit

K = "hri/c/tracker/frame"
A, B = "zidA/1", "zidB/1"
FRAME = FRAME_PERIOD_S


def feed(guard: SeqGuard, pub: str | None, seqs: range | list[int], t0: float) -> tuple[list[Verdict], float]:
    t = t0
    out = []
    for s in seqs:
        out.append(guard.check(K, pub, s, t).verdict)
        t += FRAME
    return out, t


def test_the_jump_threshold_is_34_hz_for_60_s() -> None:
    assert MAX_SEQ_JUMP == 2040


def test_a_huge_seq_is_rejected_and_the_stream_goes_on() -> None:
    g = SeqGuard()
    verdicts, t = feed(g, A, range(10), 0.0)
    assert set(verdicts) == {Verdict.ACCEPTED}
    assert g.check(K, A, 2**64 - 1, t).verdict is Verdict.JUMP
    # the high-water mark did not move: the next frames of the real stream are taken
    verdicts, _ = feed(g, A, range(10, 20), t + FRAME)
    assert set(verdicts) == {Verdict.ACCEPTED}


def test_a_huge_seq_from_another_publisher_is_a_jump_too() -> None:
    g = SeqGuard()
    _, t = feed(g, A, range(10), 0.0)
    assert g.check(K, None, 2**64 - 1, t).verdict is Verdict.JUMP
    assert g.check(K, A, 10, t + FRAME).accepted


def test_a_plausible_gap_is_accepted_and_counted_missing() -> None:
    g = SeqGuard()
    g.check(K, A, 5, 0.0)
    r = g.check(K, A, 5 + MAX_SEQ_JUMP, 0.1)
    assert r.accepted and r.missing == MAX_SEQ_JUMP - 1 and not r.restarted
    assert g.check(K, A, 6 + 2 * MAX_SEQ_JUMP, 0.2).verdict is Verdict.JUMP


def test_duplicates_and_lower_seqs_of_the_same_publisher_are_refused() -> None:
    g = SeqGuard()
    feed(g, A, range(5), 0.0)
    assert g.check(K, A, 4, 1.0).verdict is Verdict.DUPLICATE
    assert g.check(K, A, 2, 1.0).verdict is Verdict.OUT_OF_ORDER
    assert g.check(K, A, 0, 5.0).verdict is Verdict.OUT_OF_ORDER  # seq 0 is no restart, however late


def test_a_new_publisher_cannot_cut_into_a_live_stream() -> None:
    g = SeqGuard()
    _, t = feed(g, A, range(100), 0.0)
    assert g.check(K, B, 0, t).verdict is Verdict.OUT_OF_ORDER  # a restart while the old one is live
    assert g.check(K, B, 99, t).verdict is Verdict.DUPLICATE
    assert g.check(K, B, 150, t).verdict is Verdict.OTHER_PUBLISHER
    assert g.check(K, A, 100, t + FRAME).accepted


def test_a_restarted_publisher_takes_the_key_over_once_the_old_one_is_silent() -> None:
    g = SeqGuard()
    _, t = feed(g, A, range(100), 0.0)
    r = g.check(K, B, 0, t + TAKEOVER_S)
    assert r.accepted and r.restarted
    r = g.check(K, B, 1, t + TAKEOVER_S + FRAME)
    assert r.accepted and not r.restarted
    # the old publisher cannot cut in while B is live, nor come back later with old frames
    t += TAKEOVER_S + 2 * FRAME
    assert g.check(K, A, 50, t).verdict is Verdict.OTHER_PUBLISHER
    assert g.check(K, A, 50, t + TAKEOVER_S).verdict is Verdict.OUT_OF_ORDER  # its own line: 99
    r = g.check(K, A, 100, t + TAKEOVER_S)  # but it may go on where it left off
    assert r.accepted and r.restarted


def test_a_publisher_taking_a_key_over_counts_from_zero() -> None:
    g = SeqGuard()
    _, t = feed(g, A, range(100), 0.0)
    assert g.check(K, B, MAX_SEQ_JUMP + 1, t + 1.0).verdict is Verdict.JUMP
    assert g.check(K, B, MAX_SEQ_JUMP - 1, t + 1.0).accepted  # a new line starts at -1


def test_a_first_message_on_an_unknown_key_is_taken_whatever_its_seq() -> None:
    g = SeqGuard()
    r = g.check(K, A, 123_456, 0.0)  # a subscriber started mid-stream
    assert r.accepted and not r.restarted


def test_a_genuine_jump_resyncs_after_a_long_consistent_uncontested_run() -> None:
    g = SeqGuard()
    _, t = feed(g, A, range(100), 0.0)
    # the subscriber was cut off while a fast replay ran on: the stream is now 10 000 ahead
    start = 10_000
    t += 5.0
    verdicts = []
    seq = start
    while True:
        r = g.check(K, A, seq, t)
        verdicts.append(r.verdict)
        if r.accepted:
            assert r.restarted
            break
        seq += 3  # every third message (a faster replay than 34 Hz would also skip none)
        t += FRAME
        assert len(verdicts) < 200
    assert len(verdicts) >= RESYNC_FRAMES and (len(verdicts) - 1) * FRAME >= RESYNC_S - 1e-9
    assert (
        g.check(K, A, seq + 1, t + FRAME).accepted
        and g.check(K, A, 99, t + FRAME).verdict is Verdict.OUT_OF_ORDER
    )


def test_a_burst_of_forged_jumps_cannot_resync_a_live_stream() -> None:
    g = SeqGuard()
    _, t = feed(g, A, range(100), 0.0)
    real = 100
    for _ in range(20):  # 20 bursts of 100 consistent forged frames, the real stream in between
        verdicts = [g.check(K, A, 1_000_000 + k, t).verdict for k in range(100)]
        assert set(verdicts) == {Verdict.JUMP}
        assert g.check(K, A, real, t).accepted
        real += 1
        t += FRAME
    # slow forgeries, one per real frame, never run uncontested
    for k in range(3 * RESYNC_FRAMES):
        assert g.check(K, A, 2_000_000 + k, t).verdict is Verdict.JUMP
        assert g.check(K, A, real, t + FRAME / 2).accepted
        real += 1
        t += FRAME


def test_a_run_beyond_a_jump_is_broken_by_the_real_stream_in_between() -> None:
    """A forger (another identity) sends a consistent run whenever the real publisher pauses: the
    real stream accepted in between starts the run over, so the run never re-syncs the key."""
    g = SeqGuard()
    _, t = feed(g, A, range(100), 0.0)
    real, forged = 100, 10**9
    for _ in range(4):
        t += TAKEOVER_S + FRAME  # the real publisher pauses: the key may be taken over
        for _ in range(RESYNC_FRAMES // 2 + 1):
            assert g.check(K, B, forged, t).verdict is Verdict.JUMP
            forged += 1
            t += RESYNC_S / RESYNC_FRAMES
        for _ in range(RESYNC_FRAMES):  # the real stream again, for a second
            assert g.check(K, A, real, t).accepted
            assert g.check(K, B, forged, t).verdict is Verdict.JUMP  # live: no run meanwhile
            real, forged, t = real + 1, forged + 1, t + FRAME


def test_the_state_is_bounded() -> None:
    g = SeqGuard(max_keys=10, max_publishers=3)
    for k in range(100):
        g.check(f"hri/c{k}/tracker/frame", A, 0, float(k))
    assert len(g) == 10
    for p in range(50):  # publishers trying to take one key over, one after the other
        g.check(K, f"p{p}/1", p, 1000.0 + p)
    assert len(g) == 10 and g.lines() == 9 + 3
    assert g.expire(1049.0 + g.idle_s + 1) == 10 and len(g) == 0


def test_idle_keys_are_forgotten() -> None:
    g = SeqGuard(idle_s=60.0)
    g.check(K, A, 500, 0.0)
    assert g.expire(30.0) == 0 and len(g) == 1
    assert g.expire(61.0) == 1 and len(g) == 0
    assert g.check(K, A, 3, 62.0).accepted  # a fresh line


@given(st.lists(st.integers(min_value=0, max_value=2**64 - 1), max_size=60), st.integers(2, 200))
def test_no_forged_frame_blocks_the_real_stream(forged: list[int], n: int) -> None:
    """Once the real stream is known, no frame from another publisher, nor an implausible one
    claiming the real publisher's identity, keeps a single real frame out."""
    g = SeqGuard()
    t = 0.0
    assert g.check(K, A, 0, t).accepted
    for real in range(1, n):
        for f in forged[real % 7 :: 7]:
            g.check(K, None, f, t)  # any seq, from another (anonymous) publisher
            g.check(K, A, min(real + MAX_SEQ_JUMP + 1 + f, 2**64 - 1), t)  # a jump, "from" A
        t += FRAME
        assert g.check(K, A, real, t).accepted
