"""A stalled or lying predictor cannot stall the selector or steer it: the bounded wait (pairing),
the silence of a token with nothing behind it, and the checks of a prediction against its frame."""

from __future__ import annotations

import math
from functools import partial
from typing import Any, cast

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from schemas.messages import HandPrediction, TrackerFrame
from schemas.scene import DEFAULT_SCENE, load_scene
from services.dataio.sessions import SESSIONS_DIR, load_session
from services.predictor.core import PredictorCore, make_model
from services.runtime.settings import parse_settings
from services.selector.core import NEEDS_PREDICTION, STRATEGIES, WITHOUT_PREDICTION, Fallback, Inputs, Params
from services.selector.fields import decision_fields
from services.selector.guards import STAMP_TOLERANCE_S, Reach, check_prediction, screened
from services.selector.pairing import HARD_MAX_WAIT_S, MAX_BEHIND, SILENT_AFTER, Pairing, Ready, arrived
from services.selector.settings import HARD_MAX_WAIT_MS, SelectorSettings

pytestmark = pytest.mark.unit
SCENE = load_scene(DEFAULT_SCENE)
REACH = SelectorSettings().reach(SCENE)
FRAME_S = 1.0 / 34.0


def frame(k: int = 7, hand: tuple[float, float, float] = (-0.6, -0.3, 0.1)) -> TrackerFrame:
    return TrackerFrame(
        cell="c", seq=k, frame_seq=k, stamp=1.0 + k * FRAME_S, session="s", trial=0, hand=hand
    )


def prediction(f: TrackerFrame, **fields: Any) -> HandPrediction:
    values: dict[str, Any] = {
        "cell": f.cell, "seq": f.seq, "stamp": f.stamp, "frame_seq": f.frame_seq,
        "frame_wall": 0.0, "recv_wall": 0.0, "pub_wall": 0.0,
        "model": "cgp", "valid": True, "mean": f.hand, "variance": (1e-4, 1e-4, 1e-4),
        "window_s": 2.0, "horizon_s": 0.3, "fit_ms": 0.1,
    }  # fmt: skip
    values.update(fields)
    return HandPrediction.model_construct(**values)  # model_construct: NaN and the like get through


def reason(f: TrackerFrame, p: HandPrediction) -> Fallback | None:
    refusal = check_prediction(f, p, REACH)
    return None if refusal is None else refusal.reason


# -- the bounded wait ------------------------------------------------------------------------------


def test_deadline_zero_waits_for_the_prediction_but_never_past_the_hard_bound() -> None:
    """The review's stall: deadline 0 and a token with nothing behind it held every frame."""
    pairing: Pairing[str, str] = Pairing(None)
    pairing.set_predictor_alive(True, 0.0)
    assert pairing.frame("c", 0, "f0", 0.0) == []
    assert pairing.tick(HARD_MAX_WAIT_S - 1e-3) == []  # an acked replay's slow prediction still pairs
    [ready] = pairing.tick(HARD_MAX_WAIT_S)
    assert (ready.frame, ready.missing, ready.waited_s) == ("f0", Fallback.DEADLINE, HARD_MAX_WAIT_S)


def test_no_wait_beyond_the_hard_bound_can_be_asked_for() -> None:
    with pytest.raises(ValueError):
        Pairing(HARD_MAX_WAIT_S + 0.001)
    with pytest.raises(ValueError):
        Pairing(0.02, max_behind=0)
    with pytest.raises(ValidationError):
        parse_settings(SelectorSettings, ["--max-frames-behind", "0"])
    with pytest.raises(ValidationError):
        parse_settings(SelectorSettings, ["--max-wait-ms", str(HARD_MAX_WAIT_MS + 1)])
    with pytest.raises(ValidationError):
        parse_settings(SelectorSettings, ["--deadline-ms", "500", "--max-wait-ms", "400"])
    with pytest.raises(ValidationError):
        parse_settings(SelectorSettings, ["--max-wait-ms", "0"])
    assert parse_settings(SelectorSettings, ["--deadline-ms", "0"]).wait_s() == 5.0  # max_wait_ms
    assert parse_settings(SelectorSettings, ["--deadline-ms", "0", "--max-wait-ms", "250"]).wait_s() == 0.25
    assert parse_settings(SelectorSettings, []).wait_s() == 0.02


def test_frames_and_predictions_are_timed_by_their_arrival_not_by_when_the_selector_got_to_them() -> None:
    """A selector stalled 0.5 s times what queued meanwhile from its arrival (so a prediction that
    came in time is still in time), and nothing from the future (a clock step)."""

    now_mono, now_wall = 1000.0, 1_700_000_000.0  # the two clocks, passed in: exact, no sleeping
    assert arrived(now_wall - 0.5, now_mono, now_wall) == now_mono - 0.5
    assert arrived(now_wall + 60, now_mono, now_wall) == now_mono  # a clock step: not from the future


def test_a_real_time_stream_is_not_held_behind_a_long_wait() -> None:
    """deadline_ms = 0 (waits up to the hard bound) and a token with nothing behind it, frames at
    34 Hz: a frame leaves once MAX_BEHIND newer ones wait behind it; after two, nothing waits."""
    pairing: Pairing[int, str] = Pairing(None)
    pairing.set_predictor_alive(True, 0.0)
    out: list[Ready[int, str]] = []
    for k in range(40):
        out += pairing.frame("c", k, k, k * FRAME_S)
    assert [r.frame for r in out] == list(range(40))
    assert [r.missing for r in out[:SILENT_AFTER]] == [Fallback.DEADLINE] * SILENT_AFTER
    assert {r.missing for r in out[SILENT_AFTER:]} == {Fallback.PREDICTOR_SILENT}
    assert max(r.waited_s for r in out) == pytest.approx(MAX_BEHIND * FRAME_S)  # 0.47 s


def test_an_acked_replay_waits_for_slow_predictions() -> None:
    """Acked, six frames in flight: nothing overtakes them, so they wait as long as max_wait."""
    pairing: Pairing[int, str] = Pairing(5.0)
    pairing.set_predictor_alive(True, 0.0)
    for k in range(6):
        assert pairing.frame("c", k, k, 0.0) == []
    assert pairing.tick(4.9) == []
    out = [r for k in range(6) for r in pairing.prediction("c", k, f"p{k}", 4.9)]
    assert [(r.frame, r.prediction) for r in out] == [(k, f"p{k}") for k in range(6)]
    assert pairing.longest_wait_s == 4.9


def test_a_token_with_no_predictions_behind_it_costs_two_waits_then_nothing_waits() -> None:
    pairing: Pairing[int, str] = Pairing(0.02)
    pairing.set_predictor_alive(True, 0.0)
    out: list[Ready[int, str]] = []
    for k in range(10):
        out += pairing.frame("c", k, k, k * FRAME_S) + pairing.tick(k * FRAME_S + 0.02)
    assert [r.missing for r in out[:SILENT_AFTER]] == [Fallback.DEADLINE] * SILENT_AFTER
    assert [r.missing for r in out[SILENT_AFTER:]] == [Fallback.PREDICTOR_SILENT] * (10 - SILENT_AFTER)
    assert all(r.waited_s == 0 for r in out[SILENT_AFTER:]) and pairing.silent_cells() == 1
    # the predictor answers again (a late answer): the next frame waits for its prediction
    assert pairing.prediction("c", 9, "p9", 10 * FRAME_S - 0.001) == []
    assert not pairing.silent("c") and pairing.late_predictions == 1
    assert pairing.frame("c", 10, 10, 10 * FRAME_S) == []
    [ready] = pairing.prediction("c", 10, "p10", 10 * FRAME_S + 0.002)
    assert ready.prediction == "p10"


def test_a_predictor_slow_on_single_frames_is_not_taken_for_silent() -> None:
    """Every other answer comes 25 ms late (deadline 20 ms): misses, but each late answer is heard."""
    pairing: Pairing[int, str] = Pairing(0.02)
    pairing.set_predictor_alive(True, 0.0)
    out: list[Ready[int, str]] = []
    for k in range(20):
        t = k * FRAME_S
        out += pairing.frame("c", k, k, t)
        late = k % 2 == 0
        out += pairing.tick(t + 0.02) if late else []
        out += pairing.prediction("c", k, f"p{k}", t + (0.025 if late else 0.002))
    assert [r.missing for r in out] == [Fallback.DEADLINE if k % 2 == 0 else None for k in range(20)]
    assert pairing.silent_cells() == 0


def test_far_future_predictions_are_dropped_and_cannot_push_out_a_real_early_one() -> None:
    pairing: Pairing[int, str] = Pairing(0.02)
    pairing.set_predictor_alive(True, 0.0)
    pairing.frame("c", 0, 0, 0.0)
    pairing.prediction("c", 0, "p0", 0.001)
    assert pairing.prediction("c", 1, "p1", 0.002) == []  # before its frame: kept
    for k in range(1000):  # a flood of forged frame_seq far ahead
        assert pairing.prediction("c", 100 + k, "forged", 0.003) == []
    assert pairing.unpaired_predictions == 1000
    [ready] = pairing.frame("c", 1, 1, FRAME_S)
    assert ready.prediction == "p1"


def test_a_forgotten_cell_keeps_nothing_and_its_waiting_frames_leave() -> None:
    pairing: Pairing[int, str] = Pairing(0.02)
    pairing.set_predictor_alive(True, 0.0)
    for k in range(SILENT_AFTER):
        pairing.frame("c", k, k, k * FRAME_S)
        pairing.tick(k * FRAME_S + 0.02)
    assert pairing.silent("c")
    assert pairing.forget("c", 0.1) == [] and not pairing.silent("c")
    pairing.prediction("c", 4, "p4", 0.1)  # kept for frame 4
    assert pairing.frame("c", 3, 3, 0.11) == []
    [ready] = pairing.forget("c", 0.12)
    assert (ready.frame, ready.missing) == (3, Fallback.NO_PREDICTOR) and pairing.waiting() == 0
    assert pairing.frame("c", 4, 4, 0.2) == []  # p4 was forgotten with the cell: 4 waits afresh


@settings(max_examples=200, deadline=None)
@given(
    wait_s=st.none() | st.floats(0, 0.05),
    events=st.lists(
        st.tuples(
            st.sampled_from(["frame", "prediction", "stray", "tick", "down", "up"]),
            st.floats(0, 0.03),
        ),
        max_size=80,
    ),
)
def test_no_frame_waits_longer_than_its_bound_whatever_the_predictor_does(
    wait_s: float | None, events: list[tuple[str, float]]
) -> None:
    """Ticks at least every 30 ms (the service ticks every 2 ms): a frame leaves at most one tick
    after its wait ran out, in order, once, with its own prediction or a reason."""
    pairing = cast("Pairing[int, int]", Pairing(wait_s))
    pairing.set_predictor_alive(True, 0.0)
    bound = HARD_MAX_WAIT_S if wait_s is None else wait_s
    now, next_frame, next_prediction = 0.0, 0, 0
    out: list[Ready[int, int]] = []
    for kind, dt in events:
        now += dt
        out += pairing.tick(now)
        if kind == "frame":
            out += pairing.frame("c", next_frame, next_frame, now)
            next_frame += 1
        elif kind == "prediction" and next_prediction < next_frame + 3:
            out += pairing.prediction("c", next_prediction, -next_prediction, now)
            next_prediction += 1
        elif kind == "stray":  # a forged one far ahead, or one for a frame long gone
            out += pairing.prediction("c", next_frame + 10_000, 1, now)
        elif kind in ("down", "up"):
            out += pairing.set_predictor_alive(kind == "up", now)
    while pairing.waiting():  # the service keeps ticking: everything still waiting leaves in time
        now += 0.03
        out += pairing.tick(now)
    assert [r.frame for r in out] == list(range(next_frame))
    for r in out:
        assert r.waited_s <= bound + 0.03 + 1e-9
        assert r.prediction is None or r.prediction == -r.frame
        assert (r.prediction is None) == (r.missing is not None)


# -- the checks of a prediction against its frame ---------------------------------------------------


def test_what_the_predictor_really_predicts_passes_on_real_reaches() -> None:
    """Every valid prediction of the fastest-extrapolating baseline (cv) and the default model on a
    real session is used: the checks refuse nothing a real predictor sends."""
    frames = load_session(SESSIONS_DIR / "real" / "kinesis-cc25.mcap").frames
    for model in ("cv", "cgp"):
        core = PredictorCore(partial(make_model, model), 2.0, 0.3)
        for f in frames:
            p = core.step(f.cell, f.session, f.trial, f.stamp, f.hand, f.hand_velocity)
            message = prediction(f, valid=p.valid, mean=p.mean, variance=p.variance)
            assert check_prediction(f, message, REACH) is None, (model, f.frame_seq, p)


def test_a_prediction_for_another_frame_is_stale() -> None:
    f = frame()
    assert reason(f, prediction(f)) is None
    assert reason(f, prediction(f, frame_seq=f.frame_seq + 1)) == Fallback.STALE_PREDICTION
    assert reason(f, prediction(f, cell="other")) == Fallback.STALE_PREDICTION
    assert reason(f, prediction(f, stamp=f.stamp + FRAME_S)) == Fallback.STALE_PREDICTION
    assert reason(f, prediction(f, stamp=f.stamp + 2 * STAMP_TOLERANCE_S)) == Fallback.STALE_PREDICTION
    assert reason(f, prediction(f, stamp=f.stamp + STAMP_TOLERANCE_S / 2)) is None
    assert reason(f, prediction(f, stamp=math.nan)) == Fallback.STALE_PREDICTION
    # lineage is checked even on one flagged not valid; the rest of it is not used anyway
    assert reason(f, prediction(f, valid=False, stamp=0.0)) == Fallback.STALE_PREDICTION
    assert reason(f, prediction(f, valid=False, mean=(9.0, 9.0, 9.0))) is None


@pytest.mark.parametrize(
    "fields",
    [
        {"horizon_s": -0.01},  # the predicted time before the frame's
        {"horizon_s": REACH.max_horizon_s + 0.01},
        {"horizon_s": math.nan},
        {"window_s": 0.0},  # the window must lie before the frame
        {"window_s": math.inf},
        {"mean": (math.nan, 0.0, 0.0)},
        {"variance": (1e-4, -1e-4, 1e-4)},
        {"variance": (math.inf, 1e-4, 1e-4)},
    ],
)
def test_impossible_times_and_values_are_implausible(fields: dict[str, Any]) -> None:
    f = frame()
    assert reason(f, prediction(f, **fields)) == Fallback.IMPLAUSIBLE_PREDICTION


def test_a_predicted_hand_out_of_reach_in_its_horizon_is_implausible() -> None:
    f = frame()
    reach = REACH.reach_m(0.3)
    assert reach == pytest.approx(5.0 * 0.3 + 0.1)
    for axis in range(3):
        for sign in (-1, 1):
            d = [0.0, 0.0, 0.0]
            d[axis] = sign * (reach - 0.01)
            within = (f.hand[0] + d[0], f.hand[1] + d[1], f.hand[2] + d[2])
            d[axis] = sign * (reach + 0.01)
            beyond = (f.hand[0] + d[0], f.hand[1] + d[1], f.hand[2] + d[2])
            outside = math.dist(within, SCENE.human.centre) > REACH.workspace_radius_m
            expected = Fallback.IMPLAUSIBLE_PREDICTION if outside else None  # the workspace's bound
            assert reason(f, prediction(f, mean=within)) == expected
            assert reason(f, prediction(f, mean=beyond)) == Fallback.IMPLAUSIBLE_PREDICTION
    # the same point, claimed for a horizon too short to get there
    far = (f.hand[0] + 0.5, f.hand[1], f.hand[2])
    assert reason(f, prediction(f, mean=far, horizon_s=0.3)) is None
    assert reason(f, prediction(f, mean=far, horizon_s=0.05)) == Fallback.IMPLAUSIBLE_PREDICTION


def test_a_predicted_hand_outside_the_persons_workspace_is_implausible_whatever_its_horizon() -> None:
    f = frame()
    centre = SCENE.human.centre
    farthest = max(math.dist(centre, p.position) for p in SCENE.interaction)
    assert REACH.workspace_radius_m == pytest.approx(farthest + 0.5)
    up = (centre[0], centre[1], centre[2] + REACH.workspace_radius_m + 0.01)  # 2 m above the person
    assert math.dist(up, f.hand) < REACH.reach_m(1.0)  # a 1 s horizon would reach it
    assert reason(f, prediction(f, mean=up, horizon_s=1.0)) == Fallback.IMPLAUSIBLE_PREDICTION
    inside = (centre[0], centre[1], centre[2] + REACH.workspace_radius_m - 0.01)
    assert reason(f, prediction(f, mean=inside, horizon_s=1.0)) is None
    assert Reach().workspace_centre is None  # no scene: no workspace bound
    assert Reach(max_hand_speed_m_s=3.0).reach_m(0.3) == pytest.approx(1.0)


@settings(max_examples=200, deadline=None)
@given(
    offset=st.tuples(*[st.floats(-3, 3)] * 3),
    name=st.sampled_from(sorted(NEEDS_PREDICTION)),
    hand=st.sampled_from([p.position for p in SCENE.interaction] + [(-0.6, -0.3, 0.1), (-0.3, -0.5, 0.2)]),
)
def test_a_refused_prediction_is_decided_as_without_one_and_says_why(
    offset: tuple[float, float, float], name: str, hand: tuple[float, float, float]
) -> None:
    f = frame(hand=hand)
    forged = prediction(f, mean=tuple(h + o for h, o in zip(hand, offset, strict=True)))
    used, missing, refusal = screened(f, forged, None, REACH)
    assert refusal == check_prediction(f, forged, REACH)
    if math.dist(forged.mean, hand) > REACH.reach_m(forged.horizon_s):
        assert refusal is not None
    with_it, _ = decision_fields(name, f, forged, None, SCENE, Params())  # unchecked (in process)
    fields, reasons = decision_fields(name, f, used, missing, SCENE, Params())
    if refusal is None:
        assert used is forged and fields == with_it
        return
    assert used is None and missing == refusal.reason == Fallback.IMPLAUSIBLE_PREDICTION
    counterpart = STRATEGIES[WITHOUT_PREDICTION[name]](Inputs(f.hand), SCENE, Params())
    decided = (fields.point, fields.kind, fields.rule)
    assert decided == (counterpart.point, counterpart.kind, counterpart.rule)
    assert reasons[0] == Fallback.IMPLAUSIBLE_PREDICTION and fields.fallback
    assert fields.fallback_reason is not None and fields.fallback_reason.startswith(
        "implausible_prediction; no prediction: as "
    )
