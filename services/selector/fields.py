"""A ``TargetDecision``'s fields from a frame and its prediction: the strategy's decision, STG's
commitment read and kept, and why it is a fallback. Plain values; the service and the in-process
evaluation record the same."""

from __future__ import annotations

from typing import Any

from schemas.messages import HandPrediction, TrackerFrame
from schemas.scene import Scene
from services.selector.commitments import Commitments
from services.selector.core import NEEDS_BELIEF, NEEDS_PREDICTION, Inputs, Params, decide_frame


def decision_fields(
    strategy: str,
    frame: TrackerFrame,
    prediction: HandPrediction | None,
    missing: str | None,
    scene: Scene,
    params: Params,
    commitments: Commitments | None = None,
) -> tuple[dict[str, Any], tuple[str, ...]]:
    """The ``TargetDecision`` for ``frame`` and its prediction (None: missing, for ``missing``),
    as fields (the evaluation's in-process chain records the same), and why it is a fallback.
    ``commitments``: STG's per cell, read and updated (None: STG decides uncommitted each frame)."""
    usable = prediction is not None and prediction.valid and strategy in NEEDS_PREDICTION
    trial = (frame.session, frame.trial)
    kept = commitments if strategy in NEEDS_BELIEF else None
    inputs = Inputs(
        hand=frame.hand,
        predicted=prediction.mean if usable and prediction is not None else None,
        predicted_variance=prediction.variance if usable and prediction is not None else None,
        gaze_origin=frame.head_position,
        gaze_direction=frame.gaze_direction,
        goal=prediction.goal if usable and prediction is not None else None,
        committed=kept.previous(frame.cell, trial) if kept is not None else None,
        target=kept.target(frame.cell, trial) if kept is not None else None,
    )
    decision, reasons = decide_frame(strategy, inputs, missing, scene, params)
    if kept is not None:
        kept.record(frame.cell, trial, decision.rule, decision.point)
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
