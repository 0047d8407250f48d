"""The simplest honest cores: constant velocity, hold, STA, the kinematic executor, the recorder."""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from schemas.messages import TrialInfo
from schemas.scene import load_scene
from services.executor.core import KinematicExecutor
from services.predictor.core import ConstantVelocityModel, HoldModel, InputError, PredictorCore, make_model
from services.recorder.core import RecorderCore
from services.selector.core import Inputs, get_strategy, strategy_sta

pytestmark = pytest.mark.unit
SCENE = load_scene()


def test_cv_extrapolates_a_straight_line_exactly() -> None:
    core = PredictorCore(lambda: ConstantVelocityModel(5), window_s=2.0, horizon_s=0.3)
    v = np.array([0.5, -0.2, 0.1])
    for k in range(10):
        t = k / 34
        p = core.step("c", "s", 0, t, tuple(np.array([0.1, 0.2, 0.3]) + v * t), None)
    expected = np.array([0.1, 0.2, 0.3]) + v * (9 / 34 + 0.3)
    assert np.allclose(p.mean, expected, atol=1e-12)
    assert p.valid and max(p.variance) < 1e-20


def test_cv_handles_uneven_time_and_dropouts() -> None:
    core = PredictorCore(lambda: ConstantVelocityModel(5), 2.0, 0.3)
    times = [0.0, 0.03, 0.05, 0.2, 0.21, 0.5]  # a 0.3 s dropout included
    for t in times:
        p = core.step("c", "s", 0, t, (2.0 * t, 0.0, 0.0), None)
    assert p.mean[0] == pytest.approx(2.0 * (0.5 + 0.3))


def test_first_sample_is_not_a_valid_cv_prediction() -> None:
    core = PredictorCore(lambda: ConstantVelocityModel(5), 2.0, 0.3)
    p = core.step("c", "s", 0, 0.0, (1.0, 2.0, 3.0), None)
    assert not p.valid and p.mean == (1.0, 2.0, 3.0)


def test_window_restarts_on_a_new_trial_and_refuses_time_going_back() -> None:
    core = PredictorCore(lambda: ConstantVelocityModel(3), 2.0, 0.3)
    core.step("c", "s", 0, 0.0, (0.0, 0.0, 0.0), None)
    core.step("c", "s", 0, 0.1, (1.0, 0.0, 0.0), None)
    with pytest.raises(InputError, match="not after"):
        core.step("c", "s", 0, 0.05, (0.0, 0.0, 0.0), None)
    p = core.step("c", "s", 1, 0.05, (5.0, 0.0, 0.0), None)  # new trial: earlier stamps are fine
    assert not p.valid


def test_window_keeps_only_the_last_window_seconds() -> None:
    core = PredictorCore(HoldModel, 0.5, 0.1)
    for k in range(100):
        core.step("c", "s", 0, k / 34, (0.0, 0.0, 0.0), None)
    track = core._tracks["c"]
    assert track.t[-1] - track.t[0] <= 0.5 and len(track.t) == 17


def test_hold_model_and_unknown_model() -> None:
    assert make_model("none").predict(np.array([0.0]), np.array([[1.0, 2.0, 3.0]]), None, 0.3).mean == (
        1,
        2,
        3,
    )
    with pytest.raises(ValueError, match="unknown predictor model 'gp9'"):
        make_model("gp9")


points = st.tuples(*(st.floats(-1.5, 1.5, allow_nan=False) for _ in range(3)))


@given(hand=points)
def test_sta_is_the_brute_force_nearest_interaction_point(hand: tuple[float, float, float]) -> None:
    decision = strategy_sta(Inputs(hand=hand), SCENE)
    best = min(SCENE.interaction, key=lambda p: math.dist(p.position, hand))
    assert decision.point == best.id and decision.kind == "interaction" and decision.rule == "nn"


def test_unknown_strategy_is_named() -> None:
    with pytest.raises(ValueError, match="unknown strategy 'STZ'"):
        get_strategy("STZ")


def test_kinematic_executor_moves_at_its_speed_and_arrives() -> None:
    robot = KinematicExecutor(SCENE, speed_m_s=0.25)
    first = robot.step(0.0, 2)
    assert first.prop == SCENE.point(2).position and not first.moving
    a, b = np.array(SCENE.point(2).position), np.array(SCENE.point(11).position)
    snap = robot.step(1 / 34, 11)
    assert [e.kind for e in snap.events] == ["segment_start"]
    assert np.linalg.norm(np.array(snap.prop) - a) == pytest.approx(0.25 / 34)
    t, arrived_at = 1 / 34, None
    while arrived_at is None:
        t += 1 / 34
        snap = robot.step(t, 11)
        if any(e.kind == "arrived" for e in snap.events):
            arrived_at = t
    assert arrived_at == pytest.approx(1 / 34 + np.linalg.norm(b - a) / 0.25, abs=1 / 34)
    assert snap.prop == SCENE.point(11).position and not snap.moving


def test_kinematic_executor_does_not_move_over_a_stale_gap() -> None:
    robot = KinematicExecutor(SCENE, speed_m_s=0.25, stale_timeout_s=0.5)
    robot.step(0.0, 2)
    robot.step(0.03, 11)
    before = robot.prop
    snap = robot.step(5.0, 11)  # 5 s without a target
    assert snap.prop == before
    assert [e.kind for e in snap.events][:1] == ["hold"]


def _info(phase: Literal["start", "end"], frame_seq: int, trial: int = 0) -> TrialInfo:
    return TrialInfo(
        cell="c",
        seq=0,
        stamp=0.0,
        frame_seq=frame_seq,
        phase=phase,
        session="s",
        trial=trial,
        frames=3 if phase == "end" else 0,
    )


def test_recorder_counts_gaps_and_waits_for_every_stream() -> None:
    core = RecorderCore()
    core.on_trial(_info("start", 0), 0.0)
    for seq in (0, 1, 3):  # seq 2 lost
        core.on_message("c", "tracker/frame", seq, seq)
    core.on_message("c", "predictor/hand", 0, 0)
    core.on_trial(_info("end", 3), 1.0)
    assert core.due("c", 1.0, 2.0, ("predictor/hand",)) == []  # the prediction of frame 3 is missing
    core.on_message("c", "predictor/hand", 1, 3)
    [book] = core.due("c", 1.1, 2.0, ("predictor/hand",))
    fields = RecorderCore.summary_fields(book, "tracker/frame")
    assert fields["frames"] == 3 and fields["streams"]["tracker/frame"].seq_gaps == 1


def test_recorder_gives_up_waiting_after_grace() -> None:
    core = RecorderCore()
    core.on_trial(_info("start", 0), 0.0)
    core.on_trial(_info("end", 0), 1.0)
    assert len(core.due("c", 3.5, 2.0, ("predictor/hand",))) == 1
