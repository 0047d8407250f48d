"""The two readings of α (on the distance or on the threshold) and of STD's r₂ (from the predicted
hand's own point or from the hand's), each pinned by a case the other reading decides otherwise,
and the settings and sweep flags that choose them."""

from __future__ import annotations

import pytest

from schemas.scene import Scene, ScenePoint
from services.evaluation.runs import service_args
from services.evaluation.sweep.run import parse_sweep
from services.evaluation.sweep.tasks import SWEEP_FLAGS
from services.runtime.settings import parse_settings
from services.selector.core import (
    AlphaOn,
    Inputs,
    Params,
    R2From,
    strategy_stc,
    strategy_std,
    strategy_stf,
    strategy_stv,
    within,
)
from services.selector.settings import SelectorSettings
from tests.unit.test_strategies import SCENE, Gaze  # its safe points, plane, person and robot

pytestmark = pytest.mark.unit


def scene(*interaction: tuple[int, tuple[float, float, float]]) -> Scene:
    """Interaction points as given, and two safe points on the plane x = 0: 11 off to −y, 12 to +y."""
    safe = tuple(p for p in SCENE.points if p.kind == "safe")
    points = (*(ScenePoint(id=i, kind="interaction", position=p) for i, p in interaction), *safe)
    return Scene.model_validate({**SCENE.model_dump(), "name": "alpha readings", "points": points})


# two points 0.6 m apart (1's safe point is 11, 2's is 12); and two only 0.2 m apart
APART = scene((1, (-0.5, 0.0, 0.0)), (2, (-0.5, 0.6, 0.0)))
CLOSE = scene((1, (-0.5, 0.0, 0.0)), (3, (-0.5, 0.2, 0.0)))
SURE = (1e-4, 1e-4, 1e-4)  # σ 1.7 cm: STV takes the prediction as sure


def reading(alpha_on: AlphaOn, r2_from: R2From = R2From.PREDICTED) -> Params:
    return Params(r=0.2, alpha=0.8, alpha_on=alpha_on, r2_from=r2_from)


DISTANCE, THRESHOLD = reading(AlphaOn.DISTANCE), reading(AlphaOn.THRESHOLD)


def at(point: int, dx: float = 0.0, dy: float = 0.0) -> tuple[float, float, float]:
    x, y, z = (APART if point != 3 else CLOSE).point(point).position
    return (x + dx, y + dy, z)


def gaze_at(point: int) -> Gaze:
    x, y, z = APART.point(point).position
    return {"gaze_origin": (x - 1.0, y, z), "gaze_direction": (1.0, 0.0, 0.0)}


def test_within_applies_alpha_to_the_distance_or_to_the_threshold() -> None:
    assert within(0.18, 0.2, DISTANCE)  # 0.18·0.8 = 0.144 < 0.2: up to r/α = 0.25 m
    assert within(0.24, 0.2, DISTANCE)
    assert not within(0.18, 0.2, THRESHOLD)  # 0.18 ≥ 0.8·0.2 = 0.16
    assert within(0.15, 0.2, THRESHOLD)


def test_a_hand_at_0_18_m_std_distance_takes_the_point_threshold_its_safe_point() -> None:
    # hand 0.18 m from point 1, prediction 0.4 m past it (near no point)
    inputs = Inputs(hand=at(1, dx=0.18), predicted=at(1, dx=0.4))
    d = strategy_std(inputs, APART, DISTANCE)
    assert (d.point, d.kind, d.rule) == (1, "interaction", "nn")  # r₁ = 0.144 < r
    d = strategy_std(inputs, APART, THRESHOLD)
    assert (d.point, d.kind) == (11, "safe")  # 0.18 ≥ α·r; the prediction is 0.4 m from 1


def test_a_hand_at_0_18_m_of_the_gaze_point_stf_distance_takes_it_threshold_its_safe_point() -> None:
    inputs = Inputs(hand=at(1, dx=0.18), predicted=at(1, dx=0.4), **gaze_at(1))
    d = strategy_stf(inputs, APART, DISTANCE)
    assert (d.point, d.rule) == (1, "gaze")
    d = strategy_stf(inputs, APART, THRESHOLD)
    assert (d.point, d.kind) == (11, "safe")


def test_stv_reads_alpha_the_same_way_for_the_hand_and_for_its_commit_radius() -> None:
    # the hand rule: 0.18 m from point 1, an unsure prediction (σ 17 cm) elsewhere
    unsure = Inputs(hand=at(1, dx=0.18), predicted=at(2), predicted_variance=(0.01, 0.01, 0.01))
    assert strategy_stv(unsure, APART, DISTANCE).rule == "nn"
    d = strategy_stv(unsure, APART, THRESHOLD)
    assert (d.point, d.kind) == (11, "safe")  # unsure: the hand's point's safe point
    # commit_r = 0.4: a sure prediction 0.35 m from point 2 commits at 0.35·0.8 = 0.28 < 0.4, not at
    # 0.35 ≥ 0.8·0.4 = 0.32
    sure = Inputs(hand=at(1, dx=0.5), predicted=at(2, dx=0.35), predicted_variance=SURE)
    d = strategy_stv(sure, APART, DISTANCE)
    assert (d.point, d.rule) == (2, "gp")
    d = strategy_stv(sure, APART, THRESHOLD)
    assert (d.point, d.kind) == (12, "safe")


@pytest.mark.parametrize("alpha_on", list(AlphaOn))
@pytest.mark.parametrize("r2_from", list(R2From))
def test_stc_reads_neither(alpha_on: AlphaOn, r2_from: R2From) -> None:
    params = reading(alpha_on, r2_from)
    assert strategy_stc(Inputs(hand=at(1, dx=0.18)), APART, params).point == 1  # 0.18 < r
    assert strategy_stc(Inputs(hand=at(1, dx=0.21)), APART, params).point == 11


@pytest.mark.parametrize("alpha_on", list(AlphaOn))
def test_r2_from_the_hand_needs_the_prediction_at_the_hands_point(alpha_on: AlphaOn) -> None:
    # hand 0.3 m from its nearest point 1 (r₁ fails either way); the prediction 0.1 m from point 2,
    # 0.6 m from point 1: near a point, but not the hand's
    inputs = Inputs(hand=at(1, dx=0.3), predicted=at(2, dx=0.1))
    d = strategy_std(inputs, APART, reading(alpha_on, R2From.PREDICTED))
    assert (d.point, d.rule, d.hand_used) == (2, "gp", at(2, dx=0.1))
    d = strategy_std(inputs, APART, reading(alpha_on, R2From.HAND))
    assert (d.point, d.kind) == (12, "safe")  # r₂ = 0.6 m from P: the safe point of P̂ = 2


def test_r2_from_the_hand_takes_the_hands_point_when_the_prediction_confirms_it() -> None:
    # points 1 and 3 0.2 m apart; the hand 0.3 m from 1 (its nearest); the prediction 0.11 m from 1
    # and 0.09 m from 3: its own nearest is P̂ = 3, and it is within α·r = 0.16 m of P = 1
    hand, predicted = (-0.2, -0.05, 0.0), (-0.5, 0.11, 0.0)
    inputs = Inputs(hand=hand, predicted=predicted)
    d = strategy_std(inputs, CLOSE, reading(AlphaOn.THRESHOLD, R2From.HAND))
    assert (d.point, d.rule, d.hand_used) == (1, "gp", predicted)
    d = strategy_std(inputs, CLOSE, reading(AlphaOn.THRESHOLD, R2From.PREDICTED))
    assert (d.point, d.rule) == (3, "gp")


def test_stf_with_a_gaze_point_measures_r2_to_the_predicted_hands_own_point() -> None:
    # Alg. 5 line 6 writes P_gp: the hand reading of Alg. 4 does not apply past the gaze point
    inputs = Inputs(hand=at(1, dx=0.3), predicted=at(2, dx=0.1), **gaze_at(1))
    for r2_from in R2From:
        d = strategy_stf(inputs, APART, reading(AlphaOn.THRESHOLD, r2_from))
        assert (d.point, d.rule) == (2, "gp")


def test_the_default_reading_is_the_same_in_params_the_settings_and_the_toml() -> None:
    assert (Params().alpha_on, Params().r2_from) == (AlphaOn.THRESHOLD, R2From.HAND)
    settings = parse_settings(SelectorSettings, [])  # deploy/services/selector.toml
    assert settings.params() == Params()
    assert Params(alpha_on="distance", r2_from="predicted") == DISTANCE  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        Params(alpha_on="distances")  # type: ignore[arg-type]


def test_the_sweep_flags_reach_the_selectors_params() -> None:
    """``hapticflow eval --sweep alpha_on=distance,threshold r2_from=predicted,hand``: four
    settings, each reaching the selector's Params as the sweep passes it (its SWEEP_FLAGS)."""
    grid = parse_sweep(["alpha_on=distance,threshold", "r2_from=predicted,hand"])
    seen = set()
    for setting in grid:
        overrides: dict[str, list[str]] = {}
        for name, value in setting.items():
            service, flag = SWEEP_FLAGS[name]
            overrides.setdefault(service, []).extend([flag, value])
        args = service_args(["STD"], ["complete"], overrides)
        params = parse_settings(SelectorSettings, list(args.selector)).params()
        assert (params.alpha_on, params.r2_from) == (AlphaOn(setting["alpha_on"]), R2From(setting["r2_from"]))
        seen.add((params.alpha_on, params.r2_from))
    assert len(seen) == 4
