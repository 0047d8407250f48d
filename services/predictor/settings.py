"""The predictor's settings (``config/predictor.toml``, ``HF_PREDICTOR_*``, flags), and what they build."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import Field

from schemas.scene import DEFAULT_SCENE, load_scene
from schemas.timing import FRAME_RATE_HZ
from services.predictor.belief import BeliefParams, CellBeliefs, TrackFrame
from services.predictor.core import DEFAULT_MODEL, PredictorCore, make_model
from services.runtime.settings import ServiceSettings, settings_config


class PredictorSettings(ServiceSettings):
    model_config = settings_config("predictor")
    model: Literal["cgp", "egp", "egp-converged", "basic", "holrd", "cv", "none"] = DEFAULT_MODEL
    window_s: float = Field(default=2.0, gt=0, description="Sliding window, s (paper: 2.0 s = 68 frames).")
    horizon_frac: float = Field(default=0.15, ge=0, le=1, description="Horizon as a fraction of the window.")
    cv_samples: int = Field(default=5, ge=2, description="Samples in the constant-velocity fit.")
    goal_belief: bool = Field(
        default=False,
        description="Publish the goal belief over the scene's points (what STG and STGS read; off by"
        " default: ~14 us a frame, `bench cells` 75 cells with it, 100 without).",
    )
    scene: Path = Field(default=DEFAULT_SCENE, description="The scene whose interaction points it is over.")

    @property
    def horizon_s(self) -> float:
        return self.window_s * self.horizon_frac

    def core(self) -> PredictorCore:
        """The prediction core these settings describe (one model per cell and trial)."""
        return PredictorCore(lambda: make_model(self.model, self.cv_samples), self.window_s, self.horizon_s)


def cell_beliefs(settings: PredictorSettings) -> CellBeliefs | None:
    """The goal beliefs the settings ask for (None: no belief published)."""
    if not settings.goal_belief:
        return None
    interaction = load_scene(settings.scene).interaction
    return CellBeliefs([p.id for p in interaction], [p.position for p in interaction], BeliefParams())


def warm_up(settings: PredictorSettings) -> None:
    """Compile and exercise the model once before the service goes live (numba JIT, caches)."""
    t = np.arange(68) / FRAME_RATE_HZ
    x = np.column_stack([np.sin(t), np.cos(t), t]) * 0.1
    make_model(settings.model, settings.cv_samples).predict(t, x, None, settings.horizon_s)
    beliefs = cell_beliefs(settings)
    if beliefs is not None:  # the belief's compiled kernel too
        beliefs.update([TrackFrame("warm-up", 0, float(k), tuple(x[k])) for k in range(2)])
