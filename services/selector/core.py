"""Selector core: which scene point the robot should go to, from the hand (and later more).

Strategies are pure functions over plain values. This module has STA (paper §IV-C, Alg. 2): the
interaction point nearest to the hand. The other strategies join it under the same signature.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

from schemas.messages import PointKind, Vec3
from schemas.scene import Scene, ScenePoint

Rule = Literal["nn", "gp", "gaze", "safe"]


@dataclass(frozen=True)
class Decision:
    point: int
    kind: PointKind
    rule: Rule
    hand_used: Vec3


@dataclass(frozen=True)
class Inputs:
    hand: Vec3
    predicted: Vec3 | None = None
    gaze_origin: Vec3 | None = None
    gaze_direction: Vec3 | None = None


def nearest(points: tuple[ScenePoint, ...], p: Vec3) -> tuple[ScenePoint, float]:
    best = min(points, key=lambda q: math.dist(q.position, p))
    return best, math.dist(best.position, p)


def strategy_sta(inputs: Inputs, scene: Scene) -> Decision:
    """STA: nearest interaction point to the (raw) hand."""
    point, _ = nearest(scene.interaction, inputs.hand)
    return Decision(point.id, "interaction", "nn", inputs.hand)


Strategy = Callable[[Inputs, Scene], Decision]
STRATEGIES: dict[str, Strategy] = {"STA": strategy_sta}
NEEDS_PREDICTION: frozenset[str] = frozenset()


def get_strategy(name: str) -> Strategy:
    try:
        return STRATEGIES[name]
    except KeyError:
        raise ValueError(f"unknown strategy {name!r}; known: {sorted(STRATEGIES)}") from None
