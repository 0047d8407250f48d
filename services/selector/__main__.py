"""Selector service: one ``TargetDecision`` per tracker frame (``hapticflow serve selector``).

Strategies that use the prediction pair each frame with the ``HandPrediction`` of the same
``frame_seq`` (``pairing.py``). A frame waits for its prediction at most ``deadline_ms`` in real
time; ``deadline_ms = 0`` (acked replays, where every frame should get its prediction) waits up to
``max_wait_ms``; no wait ever exceeds ``pairing.HARD_MAX_WAIT_S`` (10 s), whatever the settings,
nor lasts once ``max_frames_behind`` newer frames of the cell wait behind it (real time). It
does not wait at all while no predictor's liveliness token is up for its cell, or while the
cell's predictor is silent (a token with no predictions behind it: see ``pairing.py``). A
prediction that came is checked against its frame first (``guards.py``: stamp, frame_seq, reach,
workspace); one refused is not used. Every frame decided without its prediction is decided by the
strategy's no-prediction counterpart (STB→STA, STD→STC, STF→STE, STV→STC, STG→STC, STGS→STC;
STG and STGS also when the prediction carries no goal belief), marked as a fallback with its
reason (``core.Fallback``) and counted: ``fallbacks`` and ``deadline_misses`` in the status, and
per reason in its ``extra`` (``fallback_<reason>``). STG's commitment is kept per cell
(``commitments.py``), begun anew with each trial.

Serving ``*``, a cell idle for ``idle_cell_s`` is forgotten (``Node.on_cell_expired``): its
pairing state, strategy, STG commitment and publisher go; if it comes back its targets count from seq 0 again
from a new publisher.
"""

from __future__ import annotations

import math
import sys
import time
from collections import Counter
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, field_validator, model_validator

from schemas import keys
from schemas.messages import HandPrediction, TrackerFrame
from schemas.scene import DEFAULT_SCENE, Scene, load_scene
from services.runtime import Node, Received
from services.runtime.cells import for_cell
from services.runtime.service import answer, serve
from services.runtime.settings import ServiceSettings, settings_config
from services.selector.commitments import Commitments
from services.selector.core import (
    NEEDS_BELIEF,
    NEEDS_PREDICTION,
    STRATEGIES,
    AlphaOn,
    Fallback,
    Inputs,
    Params,
    R2From,
    decide_frame,
)
from services.selector.guards import Reach, Refusal, screened
from services.selector.pairing import HARD_MAX_WAIT_S, MAX_BEHIND, Pairing, Ready

HARD_MAX_WAIT_MS = HARD_MAX_WAIT_S * 1e3
REFUSAL_LOG_S = 5.0  # a refused prediction is logged once per reason in this long


class SelectorSettings(ServiceSettings):
    model_config = settings_config("selector")
    strategy: Literal["STA", "STB", "STC", "STD", "STE", "STF", "STV", "STG", "STGS"] = "STD"
    scene: Path = DEFAULT_SCENE
    r: float = Field(default=Params.r, gt=0, description="Hand threshold r, m (paper: 0.2).")
    alpha: float = Field(default=Params.alpha, gt=0, description="Scaling α (paper: 0.8).")
    alpha_on: AlphaOn = Field(
        default=Params.alpha_on,
        description="Where α applies: 'threshold' (d < α·r: with α < 1 safe points weigh more, the"
        " paper's text) or 'distance' (d·α < r, Alg. 4/5 as written).",
    )
    r2_from: R2From = Field(
        default=Params.r2_from,
        description="STD's r₂: 'hand' (the predicted hand to the hand's nearest point, which it then"
        " takes: Alg. 4 line 6 as written) or 'predicted' (to its own nearest point).",
    )
    gaze_lambda_max: float = Field(
        default=Params.gaze_lambda_max, gt=0, description="Largest l/L for a gaze point."
    )
    sure_z: float = Field(default=Params.sure_z, gt=0, description="STV: z of a sure prediction.")
    commit_r: float = Field(
        default=Params.commit_r, gt=0, description="STV: commit radius of a sure prediction, m."
    )
    commit_p: float = Field(
        default=Params.commit_p,
        gt=0,
        lt=1,
        description="STG/STGS: commit to the most probable point once its probability (given that the"
        " hand reaches) passes this.",
    )
    release_p: float = Field(
        default=Params.release_p,
        gt=0,
        lt=1,
        description="STG/STGS: a commitment no longer the most probable point stands while it keeps"
        " this (hysteresis; at most commit_p).",
    )
    commit_rest_max: float = Field(
        default=Params.commit_rest_max,
        gt=0,
        le=1,
        description="STG/STGS: commit only while the belief's 'not reaching' is at most this.",
    )
    hold_rest_p: float = Field(
        default=Params.hold_rest_p,
        gt=0,
        le=1,
        description="STG/STGS, uncommitted: a hand at rest ('not reaching' at least this) within r"
        " (α applied) of a point holds that point.",
    )
    safety_weight: float = Field(
        default=Params.safety_weight,
        ge=0,
        description="STG, uncommitted: it keeps going where it goes unless a safe point saves expected"
        " time to the final point, counting this many s per m of its distance to the person.",
    )
    stgs_safety_weight: float = Field(
        default=Params.stgs_safety_weight,
        ge=0,
        description="STGS: STG's safety_weight, leaning to safety (a route by a safe point far from"
        " the person over the fastest one).",
    )
    deadline_ms: float = Field(
        default=20.0,
        ge=0,
        le=HARD_MAX_WAIT_MS,
        description="Real time: wait for a frame's prediction at most this long, ms"
        " (0: no real-time deadline, wait up to max_wait_ms: acked replays).",
    )
    max_wait_ms: float = Field(
        default=5000.0,
        gt=0,
        le=HARD_MAX_WAIT_MS,
        description="The longest any frame waits for its prediction, ms: deadline_ms = 0 waits this long,"
        f" at most {HARD_MAX_WAIT_MS:.0f} (an acked evaluation on 2 cores waits up to 0.24 s, over 2 s"
        " on an overloaded machine).",
    )
    max_frames_behind: int = Field(
        default=MAX_BEHIND,
        ge=1,
        le=340,
        description="A frame waits no longer once this many newer frames of its cell wait behind it"
        " (16 = 0.47 s at 34 Hz; an acked replay's --inflight must not exceed it).",
    )
    max_hand_speed_m_s: float = Field(
        default=Reach.max_hand_speed_m_s,
        gt=0,
        le=10,
        description="A prediction farther from its frame's hand than this speed × its horizon"
        " (+0.1 m) is refused, m/s.",
    )
    max_horizon_s: float = Field(
        default=Reach.max_horizon_s,
        gt=0,
        le=10,
        description="A prediction with a longer horizon is refused, s.",
    )
    workspace_margin_m: float = Field(
        default=0.5,
        ge=0,
        le=5,
        description="A predicted hand farther from the person than the farthest interaction point plus this"
        " is refused, m.",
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

    @model_validator(mode="after")
    def _wait_bounded(self) -> SelectorSettings:
        if self.deadline_ms > self.max_wait_ms:
            raise ValueError(f"deadline_ms {self.deadline_ms} exceeds max_wait_ms {self.max_wait_ms}")
        if self.release_p > self.commit_p:
            raise ValueError(f"release_p {self.release_p} exceeds commit_p {self.commit_p}")
        return self

    def params(self) -> Params:
        return Params(
            self.r,
            self.alpha,
            self.gaze_lambda_max,
            self.sure_z,
            self.commit_r,
            self.alpha_on,
            self.r2_from,
            self.commit_p,
            self.release_p,
            self.commit_rest_max,
            self.hold_rest_p,
            self.safety_weight,
            self.stgs_safety_weight,
        )

    def wait_s(self) -> float:
        """How long a frame waits for its prediction: the deadline, or without one the longest wait."""
        return (self.deadline_ms or self.max_wait_ms) / 1e3

    def reach(self, scene: Scene) -> Reach:
        return Reach.for_scene(scene, self.workspace_margin_m, self.max_hand_speed_m_s, self.max_horizon_s)

    def strategy_of(self, cell: str) -> str:
        return for_cell(cell, self.cell_strategies, self.strategy)


Frame = tuple[TrackerFrame, Received]
FALLBACKS = tuple(Fallback)  # counted per reason in the status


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


def arrived(received: Received) -> float:
    """When ``received`` came (``time.monotonic()``), not when this thread got to it: a stall of the
    selector itself does not turn a prediction that came in time into a deadline miss."""
    return time.monotonic() - max(0.0, time.time() - received.recv_wall)


def build(node: Node, settings: SelectorSettings) -> Callable[[], None] | None:
    scene = load_scene(settings.scene)
    params = settings.params()
    reach = settings.reach(scene)
    strategies: dict[str, str] = {}  # cell → its strategy
    commitments = Commitments()  # cell → STG's last commitment

    def strategy(cell: str) -> str:
        name = strategies.get(cell)
        if name is None:
            name = strategies[cell] = settings.strategy_of(cell)
        return name

    pairing: Pairing[Frame, HandPrediction] = Pairing(settings.wait_s(), settings.max_frames_behind)
    alive_tokens: set[str] = set()
    by_reason: Counter[str] = Counter()
    refusals_logged: dict[str, tuple[float, int]] = {}  # reason → (last logged, refused since)

    def refused(key: str, refusal: Refusal) -> None:
        now = time.monotonic()
        last, since = refusals_logged.get(refusal.reason, (-REFUSAL_LOG_S, 0))
        if now - last < REFUSAL_LOG_S:
            refusals_logged[refusal.reason] = (last, since + 1)
            return
        more = f" ({since} more since the last report)" if since else ""
        node.log.warning("prediction refused on %s: %s: %s%s", key, refusal.reason, refusal.detail, more)
        refusals_logged[refusal.reason] = (now, 0)

    no_belief_logged = [-math.inf]

    def publish(ready: Ready[Frame, HandPrediction]) -> None:
        frame, received = ready.frame
        prediction, missing, refusal = screened(frame, ready.prediction, ready.missing, reach)
        if refusal is not None:
            refused(keys.PREDICTOR_HAND.key(frame.cell), refusal)
        fields, reasons = decision_fields(
            strategy(frame.cell), frame, prediction, missing, scene, params, commitments
        )
        node.deadline_misses += Fallback.DEADLINE in reasons
        node.fallbacks += bool(reasons)
        if Fallback.NO_GOAL_BELIEF in reasons and time.monotonic() - no_belief_logged[0] > REFUSAL_LOG_S:
            no_belief_logged[0] = time.monotonic()  # a predictor setting: said where it shows, sparingly
            node.log.warning(
                "cell %s: predictions carry no goal belief, %s decides as STC (the predictor's"
                " goal_belief = true publishes it)", frame.cell, strategy(frame.cell),
            )  # fmt: skip
        by_reason.update(r for r in reasons if r in FALLBACKS)
        answer(node, keys.SELECTOR_TARGET, frame, received, **fields)  # its publisher goes with the cell

    def on_frame(frame: TrackerFrame, received: Received) -> None:
        if strategy(frame.cell) not in NEEDS_PREDICTION:
            publish(Ready(frame.cell, frame.frame_seq, (frame, received), None))
            return
        for ready in pairing.frame(frame.cell, frame.frame_seq, (frame, received), arrived(received)):
            publish(ready)

    def on_prediction(prediction: HandPrediction, received: Received) -> None:
        if strategy(prediction.cell) not in NEEDS_PREDICTION:  # consumed anyway: bad ones are counted
            return
        for ready in pairing.prediction(prediction.cell, prediction.frame_seq, prediction, arrived(received)):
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

    def forget(cell: str) -> None:
        """Idle for ``idle_cell_s`` (serving ``*``): what is kept for the cell goes (its frames
        still waiting, if any, are decided first, without their predictions)."""
        for ready in pairing.forget(cell, time.monotonic()):
            publish(ready)
        strategies.pop(cell, None)  # after publish, which looks it up
        commitments.forget(cell)

    node.status_extra = lambda: {
        "strategy": settings.strategy if not settings.cell_strategies else "per cell",
        "predictors_alive": len(alive_tokens),
        "silent_predictor_cells": pairing.silent_cells(),
        "waiting_frames": pairing.waiting(),
        **(
            {
                "pairing_cells": pairing.cells(),
                "strategy_cells": len(strategies),
                "commitment_cells": len(commitments),
            }
            if settings.cell == "*"
            else {}
        ),
        "wait_ms": pairing.wait_s * 1e3,
        "longest_paired_wait_ms": pairing.longest_wait_s * 1e3,
        "late_predictions": pairing.late_predictions,
        "unpaired_predictions": pairing.unpaired_predictions,
        **{f"fallback_{reason}": by_reason[reason] for reason in FALLBACKS},
    }
    node.at_close(
        lambda: node.log.info(
            "fallbacks %s; longest wait of a paired prediction %.1f ms",
            {str(reason): n for reason, n in by_reason.items()},
            pairing.longest_wait_s * 1e3,
        )
    )
    node.subscribe(keys.TRACKER_FRAME, on_frame)
    node.subscribe(keys.PREDICTOR_HAND, on_prediction)
    node.subscribe_liveliness(keys.liveliness(settings.cell, "predictor"), on_predictor)
    node.on_cell_expired(forget)
    return on_idle


def main(argv: Sequence[str] | None = None) -> None:
    serve("selector", SelectorSettings, build, argv, tick_s=0.002)  # deadlines are ms apart


if __name__ == "__main__":
    main(sys.argv[1:])
