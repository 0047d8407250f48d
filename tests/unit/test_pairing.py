"""Frames paired with their predictions: order, deadline, predictor liveliness, late and early."""

from __future__ import annotations

from typing import cast

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from services.selector.core import Fallback
from services.selector.pairing import Pairing, Ready

pytestmark = pytest.mark.unit


def alive_pairing(deadline_s: float | None = 0.02) -> Pairing[str, str]:
    pairing: Pairing[str, str] = Pairing(deadline_s)
    pairing.set_predictor_alive(True, 0.0)
    return pairing


def test_a_frame_waits_for_its_prediction_and_leaves_with_it() -> None:
    pairing = alive_pairing()
    assert pairing.frame("c", 0, "f0", 0.0) == []
    [ready] = pairing.prediction("c", 0, "p0", 0.001)
    assert (ready.frame, ready.prediction, ready.missing) == ("f0", "p0", None)


def test_a_prediction_before_its_frame_is_kept() -> None:
    pairing = alive_pairing()
    assert pairing.prediction("c", 0, "p0", 0.0) == []
    [ready] = pairing.frame("c", 0, "f0", 0.001)
    assert ready.prediction == "p0"


def test_past_the_deadline_a_frame_leaves_without_and_its_late_prediction_is_counted() -> None:
    pairing = alive_pairing(0.02)
    pairing.frame("c", 0, "f0", 0.0)
    assert pairing.tick(0.019) == []
    [ready] = pairing.tick(0.02)
    assert (ready.prediction, ready.missing) == (None, "deadline")
    assert pairing.prediction("c", 0, "p0", 0.03) == [] and pairing.late_predictions == 1


def test_frames_leave_in_order_even_when_a_later_prediction_comes_first() -> None:
    pairing = alive_pairing()
    pairing.frame("c", 0, "f0", 0.0)
    pairing.frame("c", 1, "f1", 0.001)
    assert pairing.prediction("c", 1, "p1", 0.002) == []  # f0 still waits
    assert [r.frame for r in pairing.prediction("c", 0, "p0", 0.003)] == ["f0", "f1"]


def test_without_a_predictor_nothing_waits_and_waiting_frames_leave_at_once() -> None:
    pairing = alive_pairing(None)  # no deadline: waits up to HARD_MAX_WAIT_S unless liveliness releases
    pairing.frame("c", 0, "f0", 0.0)
    assert pairing.tick(1.0) == []
    [ready] = pairing.set_predictor_alive(False, 100.0)
    assert ready.missing == "no_predictor"
    [ready] = pairing.frame("c", 1, "f1", 100.1)
    assert ready.missing == "no_predictor"
    pairing.set_predictor_alive(True, 100.2)
    assert pairing.frame("c", 2, "f2", 100.3) == []  # waiting for predictions again


def test_cells_do_not_wait_for_each_other() -> None:
    pairing = alive_pairing()
    pairing.frame("a", 0, "a0", 0.0)
    [ready] = pairing.frame("b", 0, "b0", 0.0) + pairing.prediction("b", 0, "pb", 0.001)
    assert ready.frame == "b0"


def test_a_restarted_source_counting_from_zero_again_is_paired_afresh() -> None:
    pairing = alive_pairing()
    for k in range(3):
        pairing.frame("c", k, f"f{k}", k)
        pairing.prediction("c", k, f"p{k}", k)
    pairing.frame("c", 0, "g0", 10.0)
    [ready] = pairing.prediction("c", 0, "q0", 10.0)
    assert (ready.frame, ready.prediction) == ("g0", "q0")


@settings(max_examples=200, deadline=None)
@given(
    events=st.lists(
        st.tuples(st.sampled_from(["frame", "prediction", "tick", "down", "up"]), st.floats(0, 0.05)),
        max_size=60,
    )
)
def test_every_frame_leaves_once_in_order_with_its_own_prediction(events: list[tuple[str, float]]) -> None:
    pairing = cast("Pairing[int, int]", alive_pairing(0.02))  # frames and predictions are ints here
    now, next_frame, next_prediction = 0.0, 0, 0
    out: list[Ready[int, int]] = []
    for kind, dt in events:
        now += dt
        if kind == "frame":
            out += pairing.frame("c", next_frame, next_frame, now)
            next_frame += 1
        elif kind == "prediction" and next_prediction < next_frame + 3:
            out += pairing.prediction("c", next_prediction, -next_prediction, now)
            next_prediction += 1
        elif kind in ("down", "up"):
            out += pairing.set_predictor_alive(kind == "up", now)
        else:
            out += pairing.tick(now)
    out += pairing.set_predictor_alive(False, now + 1.0)
    assert [r.frame for r in out] == list(range(next_frame))
    for r in out:
        assert r.prediction is None or r.prediction == -r.frame
        assert (r.prediction is None) == (r.missing is not None)


def test_a_cell_no_live_predictor_serves_does_not_wait() -> None:
    pairing: Pairing[str, str] = Pairing(None)
    pairing.set_predicted_cells(frozenset({"a"}), 0.0)  # a predictor for cell a only
    assert pairing.frame("a", 0, "a0", 0.0) == []
    [ready] = pairing.frame("b", 0, "b0", 0.0)
    assert ready.missing == "no_predictor"
    pairing.set_predicted_cells(frozenset({"*"}), 0.1)  # a wildcard predictor serves b too
    assert pairing.frame("b", 1, "b1", 0.1) == []


def test_forget_releases_the_waiting_frames_and_drops_everything_kept_for_the_cell() -> None:
    pairing = alive_pairing(1.0)
    for k in range(3):  # a silent cell: its _unanswered kept
        pairing.frame("s", k, f"s{k}", 0.0)
    pairing.tick(1.0)
    assert pairing.silent("s")
    pairing.frame("c", 0, "f0", 10.0)
    pairing.prediction("c", 0, "p0", 10.001)  # decided: _decided_up_to, _newest_frame, _heard
    pairing.frame("c", 1, "f1", 10.01)
    pairing.frame("c", 2, "f2", 10.02)
    pairing.prediction("c", 5, "p5", 10.03)  # early, its frame not come
    pairing.frame("other", 0, "o0", 10.0)
    assert pairing.cells() == 3
    released = pairing.forget("c", 10.5)
    assert [(r.frame, r.prediction, r.missing) for r in released] == [
        ("f1", None, Fallback.NO_PREDICTOR),
        ("f2", None, Fallback.NO_PREDICTOR),
    ]
    assert released[0].waited_s == pytest.approx(0.49)
    assert pairing.forget("s", 10.5) == [] and not pairing.silent("s")
    assert pairing.cells() == 1 and pairing.waiting() == 1  # "other" untouched
    assert pairing.forget("never-seen", 10.5) == []
    # the cell comes back as new: seq 0 waits for its own prediction, not the old early one
    assert pairing.frame("c", 0, "g0", 11.0) == []
    [ready] = pairing.prediction("c", 0, "q0", 11.001)
    assert (ready.frame, ready.prediction) == ("g0", "q0")
    assert pairing.frame("c", 5, "g5", 11.01) == []  # the forgotten early p5 is not paired with it
