"""Selector service: one ``TargetDecision`` per tracker frame (``hapticflow serve selector``)."""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Literal

from schemas import keys
from schemas.messages import TrackerFrame
from schemas.scene import DEFAULT_SCENE, load_scene
from services.runtime import Node, Received
from services.runtime.service import CellPublishers, serve
from services.runtime.settings import ServiceSettings, settings_config
from services.selector.core import Inputs, Params, get_strategy


class SelectorSettings(ServiceSettings):
    model_config = settings_config("selector")
    strategy: Literal["STA"] = "STA"
    scene: Path = DEFAULT_SCENE


def build(node: Node, settings: SelectorSettings) -> Callable[[], None] | None:
    scene = load_scene(settings.scene)
    decide = get_strategy(settings.strategy)
    params = Params()
    out = CellPublishers(node, keys.SELECTOR_TARGET)

    def on_frame(frame: TrackerFrame, received: Received) -> None:
        decision = decide(
            Inputs(hand=frame.hand, gaze_origin=frame.head_position, gaze_direction=frame.gaze_direction),
            scene,
            params,
        )
        out.answer(
            frame,
            received,
            strategy=settings.strategy,
            point=decision.point,
            kind=decision.kind,
            rule=decision.rule,
            hand_used=decision.hand_used,
        )

    node.subscribe(keys.TRACKER_FRAME, on_frame)
    # Predictions are consumed from the start so bad ones are counted here too (the strategies
    # that use them arrive with the selector issue).
    node.subscribe(keys.PREDICTOR_HAND, lambda _p, _r: None)
    return None


def main(argv: Sequence[str] | None = None) -> None:
    serve("selector", SelectorSettings, build, argv)


if __name__ == "__main__":
    main(sys.argv[1:])
