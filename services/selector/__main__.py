"""Selector service: one ``TargetDecision`` per tracker frame (``hapticflow serve selector``).

Strategies that use the prediction pair each frame with the ``HandPrediction`` of the same
``frame_seq`` (``pairing.py``). In real time a frame waits for its prediction at most
``deadline_ms``; then, or at once while no predictor's liveliness token is up, it is decided by
the strategy's no-prediction counterpart (STB→STA, STD→STC, STF→STE, STV→STC), marked as a
fallback with its reason and counted (deadline misses apart). ``deadline_ms = 0`` waits as long as
a predictor is alive (acked replays, where every frame must get its prediction).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, field_validator

from schemas import keys
from schemas.messages import HandPrediction, TrackerFrame
from schemas.scene import DEFAULT_SCENE, Scene, load_scene
from services.runtime import Node, Received
from services.runtime.cells import for_cell
from services.runtime.service import CellPublishers, serve
from services.runtime.settings import ServiceSettings, settings_config
from services.selector.core import NEEDS_PREDICTION, STRATEGIES, Inputs, Params, decide_frame
from services.selector.pairing import Pairing, Ready


class SelectorSettings(ServiceSettings):
    model_config = settings_config("selector")
    strategy: Literal["STA", "STB", "STC", "STD", "STE", "STF", "STV"] = "STD"
    scene: Path = DEFAULT_SCENE
    r: float = Field(default=Params.r, gt=0, description="Hand threshold r, m (paper: 0.2).")
    alpha: float = Field(default=Params.alpha, gt=0, description="Distance scaling α (paper: 0.8).")
    gaze_lambda_max: float = Field(
        default=Params.gaze_lambda_max, gt=0, description="Largest l/L for a gaze point."
    )
    sure_z: float = Field(default=Params.sure_z, gt=0, description="STV: z of a sure prediction.")
    commit_r: float = Field(
        default=Params.commit_r, gt=0, description="STV: commit radius of a sure prediction, m."
    )
    deadline_ms: float = Field(
        default=20.0, ge=0, description="Wait for a frame's prediction at most this long (0: no limit)."
    )
    cell_strategies: dict[str, str] = Field(
        default_factory=dict,
        description="Per-cell strategy: cell-name pattern (fnmatch) → strategy (first match; else strategy).",
    )

    @field_validator("cell_strategies")
    @classmethod
    def _known_strategies(cls, value: dict[str, str]) -> dict[str, str]:
        bad = {p: s for p, s in value.items() if s not in STRATEGIES}
        if bad:
            raise ValueError(f"unknown strategies {bad}; known: {sorted(STRATEGIES)}")
        return value

    def params(self) -> Params:
        return Params(self.r, self.alpha, self.gaze_lambda_max, self.sure_z, self.commit_r)

    def strategy_of(self, cell: str) -> str:
        return for_cell(cell, self.cell_strategies, self.strategy)


Frame = tuple[TrackerFrame, Received]


def decision_fields(
    strategy: str,
    frame: TrackerFrame,
    prediction: HandPrediction | None,
    missing: str | None,
    scene: Scene,
    params: Params,
) -> tuple[dict[str, Any], tuple[str, ...]]:
    """The ``TargetDecision`` for ``frame`` and its prediction (None: missing, for ``missing``),
    as fields (the evaluation's in-process chain records the same), and why it is a fallback."""
    usable = prediction is not None and prediction.valid and strategy in NEEDS_PREDICTION
    inputs = Inputs(
        hand=frame.hand,
        predicted=prediction.mean if usable and prediction is not None else None,
        predicted_variance=prediction.variance if usable and prediction is not None else None,
        gaze_origin=frame.head_position,
        gaze_direction=frame.gaze_direction,
    )
    decision, reasons = decide_frame(strategy, inputs, missing, scene, params)
    fields = {
        "strategy": strategy,
        "point": decision.point,
        "kind": decision.kind,
        "rule": decision.rule,
        "hand_used": decision.hand_used,
        "fallback": bool(reasons),
        "fallback_reason": "; ".join(reasons) or None,
    }
    return fields, reasons


def build(node: Node, settings: SelectorSettings) -> Callable[[], None] | None:
    scene = load_scene(settings.scene)
    params = settings.params()
    strategies: dict[str, str] = {}  # cell → its strategy

    def strategy(cell: str) -> str:
        name = strategies.get(cell)
        if name is None:
            name = strategies[cell] = settings.strategy_of(cell)
        return name

    out = CellPublishers(node, keys.SELECTOR_TARGET)
    pairing: Pairing[Frame, HandPrediction] = Pairing(settings.deadline_ms / 1e3 or None)
    alive_tokens: set[str] = set()

    def publish(ready: Ready[Frame, HandPrediction]) -> None:
        frame, received = ready.frame
        fields, reasons = decision_fields(
            strategy(frame.cell), frame, ready.prediction, ready.missing, scene, params
        )
        node.deadline_misses += "deadline" in reasons
        node.fallbacks += bool(reasons)
        out.answer(frame, received, **fields)

    def on_frame(frame: TrackerFrame, received: Received) -> None:
        if strategy(frame.cell) not in NEEDS_PREDICTION:
            publish(Ready(frame.cell, frame.frame_seq, (frame, received), None))
            return
        for ready in pairing.frame(frame.cell, frame.frame_seq, (frame, received), time.monotonic()):
            publish(ready)

    def on_prediction(prediction: HandPrediction, _received: Received) -> None:
        if strategy(prediction.cell) not in NEEDS_PREDICTION:  # consumed anyway: bad ones are counted
            return
        for ready in pairing.prediction(prediction.cell, prediction.frame_seq, prediction, time.monotonic()):
            publish(ready)

    def on_predictor(key: str, alive: bool) -> None:
        if alive:
            alive_tokens.add(key)
        else:
            alive_tokens.discard(key)
        node.log.info("predictor %s %s (%d alive)", key, "up" if alive else "gone", len(alive_tokens))
        cells = frozenset(keys.parse_key(token).cell for token in alive_tokens)  # "*": a wildcard one
        for ready in pairing.set_predicted_cells(cells, time.monotonic()):
            publish(ready)

    def on_idle() -> None:
        for ready in pairing.tick(time.monotonic()):
            publish(ready)

    node.status_extra = lambda: {
        "strategy": settings.strategy if not settings.cell_strategies else "per cell",
        "predictors_alive": len(alive_tokens),
        "waiting_frames": pairing.waiting(),
        "late_predictions": pairing.late_predictions,
    }
    node.subscribe(keys.TRACKER_FRAME, on_frame)
    node.subscribe(keys.PREDICTOR_HAND, on_prediction)
    node.subscribe_liveliness(keys.liveliness(settings.cell, "predictor"), on_predictor)
    return on_idle


def main(argv: Sequence[str] | None = None) -> None:
    serve("selector", SelectorSettings, build, argv, tick_s=0.002)  # deadlines are ms apart


if __name__ == "__main__":
    main(sys.argv[1:])
