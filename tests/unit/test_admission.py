"""``admission``: the node's verdict on a decoded message's cell and seq, from plain values (no Zenoh)."""

from __future__ import annotations

import pytest

from schemas.codec import DecodeError, Rejection
from schemas.timing import FRAME_PERIOD_S
from services.runtime.admission import ACCEPTED, Accepted, Rejected, judge_cell, judge_seq, seq_judgement
from services.runtime.seq import MAX_SEQ_JUMP, TAKEOVER_S, SeqGuard, SeqResult, Verdict

pytestmark = pytest.mark.unit

K = "hri/c1/tracker/frame"
A, B = "zidA/1", "zidB/1"
FRAME = FRAME_PERIOD_S


@pytest.mark.parametrize(
    ("cell", "key_cell", "served", "verdict"),
    [
        ("c1", "c1", "c1", ACCEPTED),
        ("c1", "c1", "*", ACCEPTED),  # a wildcard service takes every cell
        ("c2", "c1", "c1", Rejection.WRONG_CELL),  # not its key's cell
        ("c2", "c1", "*", Rejection.WRONG_CELL),  # not its key's cell, even serving *
        ("c2", "c2", "c1", Rejection.WRONG_CELL),  # its key's, but not the served cell
    ],
)
def test_a_message_must_be_for_its_keys_cell_and_the_served_one(
    cell: str, key_cell: str, served: str, verdict: Accepted | Rejection
) -> None:
    judged = judge_cell(cell, key=f"hri/{key_cell}/tracker/frame", key_cell=key_cell, served=served)
    if isinstance(verdict, Accepted):
        assert judged == verdict
    else:
        assert isinstance(judged, Rejected) and judged.reason is verdict


def test_a_wrong_cell_names_the_cell_the_key_and_the_served_one() -> None:
    judged = judge_cell("c2", key=K, key_cell="c1", served="c1")
    assert judged == Rejected(Rejection.WRONG_CELL, f"message for cell 'c2' on {K} (serving 'c1')")


def test_a_stream_through_the_guard_gets_each_verdict() -> None:
    """One publisher's stream with a duplicate, a step back, a gap, a jump; then another publisher
    cutting in while it is live, and taking the key over once it is silent."""
    guard = SeqGuard()
    t = 0.0

    def judge(publisher: str, seq: int, dt: float = FRAME) -> Accepted | Rejected:
        nonlocal t
        t += dt
        return judge_seq(guard, K, publisher, seq, t)

    assert judge(A, 0) == ACCEPTED  # a first message: whatever it counts from
    assert judge(A, 1) == ACCEPTED
    assert judge(A, 1) == Rejected(Rejection.DUPLICATE_SEQ, f"seq 1 after 1 on {K}")
    assert judge(A, 0) == Rejected(Rejection.OUT_OF_ORDER, f"seq 0 after 1 on {K}")
    assert judge(A, 5) == Accepted(restarted=False, missing=3)  # 2, 3 and 4 never came
    jump = 5 + MAX_SEQ_JUMP + 1
    assert judge(A, jump) == Rejected(
        Rejection.SEQ_JUMP, f"seq {jump} after 5 on {K} (more than {MAX_SEQ_JUMP} ahead)"
    )
    assert judge(A, 6) == ACCEPTED  # the jump moved nothing
    assert judge(B, 7) == Rejected(
        Rejection.OTHER_PUBLISHER, f"seq 7 after 6 on {K} from {B}, while another publishes it"
    )
    assert judge(B, 0, dt=TAKEOVER_S + 0.1) == Accepted(restarted=True, missing=0)  # a takeover
    assert judge(B, 1) == ACCEPTED
    assert judge(A, 7) == Rejected(
        Rejection.OTHER_PUBLISHER, f"seq 7 after 1 on {K} from {A}, while another publishes it"
    )


def test_a_jump_names_the_guards_own_limit() -> None:
    guard = SeqGuard(max_jump=10)
    assert judge_seq(guard, K, A, 0, 0.0) == ACCEPTED
    judged = judge_seq(guard, K, A, 11, FRAME)
    assert judged == Rejected(Rejection.SEQ_JUMP, f"seq 11 after 0 on {K} (more than 10 ahead)")


@pytest.mark.parametrize(
    ("verdict", "reason"),
    [
        (Verdict.DUPLICATE, Rejection.DUPLICATE_SEQ),
        (Verdict.OUT_OF_ORDER, Rejection.OUT_OF_ORDER),
        (Verdict.JUMP, Rejection.SEQ_JUMP),
        (Verdict.OTHER_PUBLISHER, Rejection.OTHER_PUBLISHER),
    ],
)
def test_every_seq_verdict_is_its_rejection(verdict: Verdict, reason: Rejection) -> None:
    judged = seq_judgement(SeqResult(verdict, 3), K, A, 2)
    assert isinstance(judged, Rejected) and judged.reason is reason
    assert verdict == reason  # the same text as the guard's own verdict


def test_a_rejection_becomes_the_error_the_node_counts() -> None:
    err = Rejected(Rejection.OUT_OF_ORDER, "seq 0 after 1").error()
    assert isinstance(err, DecodeError) and err.reason is Rejection.OUT_OF_ORDER
    assert str(err) == "out_of_order: seq 0 after 1"
