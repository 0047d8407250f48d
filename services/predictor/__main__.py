"""Predictor service: one ``HandPrediction`` per tracker frame (``hapticflow serve predictor``)."""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from typing import Literal

import numpy as np
from pydantic import Field

from schemas import keys
from schemas.codec import DecodeError
from schemas.messages import TrackerFrame
from services.predictor.core import DEFAULT_MODEL, InputError, PredictorCore, Sample, make_model
from services.runtime import Node, Received
from services.runtime.service import CellPublishers, serve
from services.runtime.settings import ServiceSettings, settings_config


class PredictorSettings(ServiceSettings):
    model_config = settings_config("predictor")
    model: Literal["cgp", "egp", "egp-converged", "basic", "holrd", "cv", "none"] = DEFAULT_MODEL
    window_s: float = Field(default=2.0, gt=0, description="Sliding window, s (paper: 2.0 s = 68 frames).")
    horizon_frac: float = Field(default=0.15, ge=0, le=1, description="Horizon as a fraction of the window.")
    cv_samples: int = Field(default=5, ge=2, description="Samples in the constant-velocity fit.")


def build(node: Node, settings: PredictorSettings) -> Callable[[], None] | None:
    horizon_s = settings.window_s * settings.horizon_frac
    core = PredictorCore(
        lambda: make_model(settings.model, settings.cv_samples), settings.window_s, horizon_s
    )
    node.status_extra = lambda: {f"faults_{kind}": n for kind, n in core.faults.items()}
    out = CellPublishers(node, keys.PREDICTOR_HAND)
    pending: list[tuple[TrackerFrame, Received]] = []

    def on_frame(frame: TrackerFrame, received: Received) -> None:
        if received.restarted:
            # the tracker restarted: its frames begin a new window even within the same session
            # and trial (else each would be refused as going back in time until the new stamps
            # passed the old ones)
            predict_pending()
            core.reset(frame.cell)
            node.log.warning("cell %s: frames restarted (seq 0 after a higher one): window reset", frame.cell)
        pending.append((frame, received))

    def predict_pending() -> None:
        """Every frame that arrived since the last batch, all cells fitted together."""
        if not pending:
            return
        batch = pending[:]
        pending.clear()
        samples = [Sample(f.cell, f.session, f.trial, f.stamp, f.hand, f.hand_velocity) for f, _ in batch]
        for (frame, received), p in zip(batch, core.step_batch(samples), strict=True):
            if isinstance(p, InputError):
                node.reject(received.key, DecodeError("out_of_order", str(p)))
                continue
            out.answer(
                frame,
                received,
                model=core.model_name,
                valid=p.valid,
                mean=p.mean,
                variance=p.variance,
                window_s=settings.window_s,
                horizon_s=horizon_s,
                fit_ms=p.fit_ms,
                hyperparameters=p.hyperparameters,
            )

    node.subscribe(keys.TRACKER_FRAME, on_frame)
    return predict_pending


def warm_up(settings: PredictorSettings) -> None:
    """Compile and exercise the model once before the service goes live (numba JIT, caches)."""
    t = np.arange(68) / 34.0
    x = np.column_stack([np.sin(t), np.cos(t), t]) * 0.1
    make_model(settings.model, settings.cv_samples).predict(
        t, x, None, settings.window_s * settings.horizon_frac
    )


def main(argv: Sequence[str] | None = None) -> None:
    serve("predictor", PredictorSettings, build, argv, prepare=warm_up)


if __name__ == "__main__":
    main(sys.argv[1:])
