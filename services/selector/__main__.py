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
from typing import Literal

from pydantic import Field

from schemas import keys
from schemas.messages import HandPrediction, TrackerFrame
from schemas.scene import DEFAULT_SCENE, load_scene
from services.runtime import Node, Received
from services.runtime.service import CellPublishers, serve
from services.runtime.settings import ServiceSettings, settings_config
from services.selector.core import NEEDS_PREDICTION, Inputs, Params, get_strategy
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


Frame = tuple[TrackerFrame, Received]


def build(node: Node, settings: SelectorSettings) -> Callable[[], None] | None:
    scene = load_scene(settings.scene)
    params = Params(settings.r, settings.alpha, settings.gaze_lambda_max, settings.sure_z, settings.commit_r)
    decide = get_strategy(settings.strategy)
    uses_prediction = settings.strategy in NEEDS_PREDICTION
    out = CellPublishers(node, keys.SELECTOR_TARGET)
    pairing: Pairing[Frame, HandPrediction] = Pairing(settings.deadline_ms / 1e3 or None)
    alive_tokens: set[str] = set()

    def publish(ready: Ready[Frame, HandPrediction]) -> None:
        frame, received = ready.frame
        p = ready.prediction
        usable = p is not None and p.valid
        inputs = Inputs(
            hand=frame.hand,
            predicted=p.mean if usable and p is not None else None,
            predicted_variance=p.variance if usable and p is not None else None,
            gaze_origin=frame.head_position,
            gaze_direction=frame.gaze_direction,
        )
        decision = decide(inputs, scene, params)
        reasons: list[str] = []
        if uses_prediction and not usable:
            reasons.append(ready.missing or "prediction_not_valid")
            node.deadline_misses += ready.missing == "deadline"
        if decision.note is not None:
            reasons.append(decision.note)
        node.fallbacks += bool(reasons)
        out.answer(
            frame,
            received,
            strategy=settings.strategy,
            point=decision.point,
            kind=decision.kind,
            rule=decision.rule,
            hand_used=decision.hand_used,
            fallback=bool(reasons),
            fallback_reason="; ".join(reasons) or None,
        )

    def on_frame(frame: TrackerFrame, received: Received) -> None:
        if not uses_prediction:
            publish(Ready(frame.cell, frame.frame_seq, (frame, received), None))
            return
        for ready in pairing.frame(frame.cell, frame.frame_seq, (frame, received), time.monotonic()):
            publish(ready)

    def on_prediction(prediction: HandPrediction, _received: Received) -> None:
        if not uses_prediction:  # consumed anyway, so bad predictions are counted here too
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
        "strategy": settings.strategy,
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
