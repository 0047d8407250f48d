"""Sanity checks of a prediction against the frame it is paired with, before the selector uses it.

Pure: plain values in (the frame's and the prediction's fields), a refusal or None out. The
predictor is another process on the network; whoever can publish on ``hri/<cell>/predictor/hand``
can send anything that decodes. What the codec cannot know, because it needs the frame, is checked
here; a refused prediction is not used: the frame is decided as without one (``WITHOUT_PREDICTION``),
with the refusal's reason (a ``Fallback``), and counted per reason.

- ``stale_prediction`` — it answers another frame: its cell, ``frame_seq`` or ``stamp`` (the
  source frame's session time, copied by the predictor; within ``STAMP_TOLERANCE_S``) differ from
  the frame's.
- ``implausible_prediction`` — no hand could be where it says, when it says:
  - times: ``horizon_s`` and ``window_s`` finite, the window before the frame and the predicted time
    not before it (``window_s > 0``, ``0 ≤ horizon_s ≤ max_horizon_s``);
  - values: mean and variance finite, variance ≥ 0;
  - reach: the predicted hand within ``max_hand_speed_m_s · horizon_s + slack_m`` of the frame's
    hand, 5 m/s and 0.1 m by default (1.6 m at the 0.3 s horizon). A seated reach is slower: the
    bundled sessions peak at 1.6–1.8 m/s, 2.9 m/s frame to frame with tracker noise; over all of
    them the valid means of ``cgp`` lie at most 0.68 m from the hand at 0.3 s, of ``cv`` 0.88 m;
    ``egp`` overshoots twice in 14450 (kinesis trial 2 at 32.7 s: 1.6 m from the hand, then 1.3 m
    but 1.8 m from the person): both refused, by the reach and by the workspace;
  - workspace: the predicted hand within ``workspace_radius_m`` of the person (the scene's human
    sphere centre): as far as the farthest interaction point plus a margin, 0.5 m by default
    (1.53 m in the cockpit; the valid means of cgp and cv lie at most 1.25 and 1.38 m from it).

A prediction flagged not valid by the predictor is not used anyway (``prediction_not_valid``): only
its lineage is checked. The in-process evaluation does not check: its predictions come from the
predictor core in the same process, not from the network (and real ones pass: a unit test).

What these checks cannot catch is a forged prediction that is plausible (the right stamp, a point a
hand could reach): its effect is bounded by the reach and the workspace, and only authenticating
the publisher (Zenoh access control) removes it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final, Protocol, TypeVar

from schemas.messages import Vec3
from schemas.scene import Scene
from services.selector.core import Fallback

STAMP_TOLERANCE_S: Final = 1e-6  # a stamp is copied, not computed: equal up to a µs (a frame is 29 ms)


class FrameFields(Protocol):
    """What the checks read of a tracker frame."""

    @property
    def cell(self) -> str: ...
    @property
    def frame_seq(self) -> int: ...
    @property
    def stamp(self) -> float: ...
    @property
    def hand(self) -> Vec3: ...


class PredictionFields(Protocol):
    """What the checks read of a hand prediction."""

    @property
    def cell(self) -> str: ...
    @property
    def frame_seq(self) -> int: ...
    @property
    def stamp(self) -> float: ...
    @property
    def valid(self) -> bool: ...
    @property
    def mean(self) -> Vec3: ...
    @property
    def variance(self) -> Vec3: ...
    @property
    def horizon_s(self) -> float: ...
    @property
    def window_s(self) -> float: ...


@dataclass(frozen=True)
class Reach:
    """Where a human hand can be: the bounds a prediction must keep to be used."""

    max_hand_speed_m_s: float = 5.0
    max_horizon_s: float = 2.0  # the predictor's horizon is at most its window (2.0 s by default)
    slack_m: float = 0.1  # tracker noise on the frame's hand and the models' overshoot
    workspace_centre: Vec3 | None = None  # None: no workspace bound
    workspace_radius_m: float = math.inf

    def __post_init__(self) -> None:
        bounds = (self.max_hand_speed_m_s, self.max_horizon_s, self.workspace_radius_m)
        if not all(b > 0 for b in bounds) or not (math.isfinite(self.slack_m) and self.slack_m >= 0):
            raise ValueError(f"reach bounds must be positive, got {self}")

    @classmethod
    def for_scene(
        cls, scene: Scene, margin_m: float, max_hand_speed_m_s: float = 5.0, max_horizon_s: float = 2.0
    ) -> Reach:
        """The person's workspace in ``scene``: around the human sphere's centre, out to the
        farthest interaction point (the hand must reach them all) plus ``margin_m``."""
        centre = scene.human.centre
        farthest = max(math.dist(centre, p.position) for p in scene.interaction)
        return cls(
            max_hand_speed_m_s, max_horizon_s, workspace_centre=centre, workspace_radius_m=farthest + margin_m
        )

    def reach_m(self, horizon_s: float) -> float:
        """How far the hand can get from where the frame saw it within ``horizon_s``."""
        return self.max_hand_speed_m_s * horizon_s + self.slack_m


@dataclass(frozen=True)
class Refusal:
    reason: Fallback  # STALE_PREDICTION or IMPLAUSIBLE_PREDICTION
    detail: str


def _finite(values: tuple[float, ...]) -> bool:
    return all(math.isfinite(v) for v in values)


def check_prediction(frame: FrameFields, prediction: PredictionFields, reach: Reach) -> Refusal | None:
    """None if ``prediction`` may be used for ``frame`` (or is not valid: not used anyway), else
    why it is refused."""
    stale = Fallback.STALE_PREDICTION
    if prediction.cell != frame.cell:
        return Refusal(stale, f"for cell {prediction.cell!r}, paired with a frame of {frame.cell!r}")
    if prediction.frame_seq != frame.frame_seq:
        return Refusal(stale, f"answers frame {prediction.frame_seq}, paired with frame {frame.frame_seq}")
    if not (math.isfinite(prediction.stamp) and abs(prediction.stamp - frame.stamp) <= STAMP_TOLERANCE_S):
        return Refusal(stale, f"stamp {prediction.stamp!r}, its frame's is {frame.stamp!r}")
    if not prediction.valid:
        return None
    bad = Fallback.IMPLAUSIBLE_PREDICTION
    horizon, window = prediction.horizon_s, prediction.window_s
    if not (_finite((horizon, window)) and window > 0 and 0 <= horizon <= reach.max_horizon_s):
        return Refusal(
            bad, f"horizon {horizon!r} s, window {window!r} s (horizon within [0, {reach.max_horizon_s}] s)"
        )
    if not (_finite(prediction.mean) and _finite(prediction.variance)) or min(prediction.variance) < 0:
        return Refusal(bad, f"mean {prediction.mean!r}, variance {prediction.variance!r}")
    moved = math.dist(prediction.mean, frame.hand)
    if not moved <= reach.reach_m(horizon):
        return Refusal(
            bad,
            f"predicted hand {moved:.3f} m from the frame's in {horizon:.3f} s"
            f" (at most {reach.reach_m(horizon):.3f} m at {reach.max_hand_speed_m_s} m/s)",
        )
    if reach.workspace_centre is not None:
        off = math.dist(prediction.mean, reach.workspace_centre)
        if not off <= reach.workspace_radius_m:
            return Refusal(
                bad,
                f"predicted hand {off:.3f} m from the person (workspace {reach.workspace_radius_m:.3f} m)",
            )
    return None


P = TypeVar("P", bound=PredictionFields)


def screened(
    frame: FrameFields, prediction: P | None, missing: str | None, reach: Reach
) -> tuple[P | None, str | None, Refusal | None]:
    """The frame's prediction as its decision may use it: itself (with the pairing's ``missing``),
    or, refused, None with the refusal's reason, and the refusal."""
    if prediction is None:
        return None, missing, None
    refusal = check_prediction(frame, prediction, reach)
    if refusal is None:
        return prediction, missing, None
    return None, refusal.reason, refusal
