"""STG's two pure parts (issue 14): when to commit to a point, and where to wait while unsure.

**Commitment with hysteresis.** The belief's probabilities over the points are read conditional
on reaching (the "not reaching" state left out, so a hand resting at the point it went to keeps
its commitment). STG commits to the most probable point once its probability passes
``commit_p`` (and "not reaching" is at most ``commit_rest_max``), never to the point the hand
last rested at (its origin: a reach goes somewhere); a commitment stands while its point
stays the most probable or keeps at least ``release_p``, and moves to another point only when
that one passes ``commit_p`` — one noisy frame does not undo it.

**The hedge.** Uncommitted, the robot keeps going where it goes, or goes by the safe point s that
minimises the expected time to the final point under the belief — the way to s and then
E_q[|s − g|] / ``speed_m_s`` — minus ``safety_weight`` seconds per metre of its distance to the
person (STGS weighs it; with no weight a detour never pays, so STG holds). A hand resting within r
of a point (the person touching it) keeps the robot there instead.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class GoalParams:
    commit_p: float = 0.7  # commit once the most probable point has this (conditional on reaching)
    release_p: float = 0.3  # a commitment no longer most probable stands while it keeps this
    commit_rest_max: float = 0.5  # commit only while "not reaching" is at most this
    hold_rest_p: float = 0.5  # uncommitted, a hand this surely at rest within r holds its point
    safety_weight: float = 0.0  # s per m of the hedge's distance to the person (STGS: > 0)
    speed_m_s: float = 0.25  # the speed the expected time is counted at (the executor's Vr)

    def __post_init__(self) -> None:
        if not 0 < self.release_p <= self.commit_p < 1:
            raise ValueError(f"want 0 < release_p <= commit_p < 1, got {self.release_p}, {self.commit_p}")
        if not 0 < self.commit_rest_max <= 1 or not 0 < self.hold_rest_p <= 1:
            raise ValueError(f"rest thresholds must be in (0, 1], got {self}")
        if self.safety_weight < 0 or self.speed_m_s <= 0:
            raise ValueError(f"want safety_weight >= 0 and speed_m_s > 0, got {self}")


def reaching(probabilities: Array) -> Array:
    """The points' probabilities given that the hand reaches (the last state left out)."""
    points = probabilities[:-1]
    total = float(points.sum())
    return points / total if total > 0 else np.full(len(points), 1.0 / len(points))


def committed_point(
    probabilities: Array,
    previous: int | None,
    params: GoalParams,
    origin: int | None = None,
    *,
    origin_known: bool = True,
) -> int | None:
    """Index of the point committed to after this frame (None: not committed), from the belief
    (the points, then "not reaching"), the commitment of the frame before and the belief's
    ``origin`` (the point the hand last rested at): a reach goes somewhere, so a new commitment
    is never to its origin (as a hand starts, the point it leaves still leads for a few frames),
    nor made before the belief knows one (``origin_known``: the hand has not yet rested by a point,
    as in a trial's first frames, when any point near the hand looks likely)."""
    q = reaching(probabilities)
    best = int(np.argmax(q))
    can_commit = float(probabilities[-1]) <= params.commit_rest_max and origin_known and best != origin
    if previous is not None:
        if best != previous and q[best] >= params.commit_p and can_commit:
            return best
        if best == previous or q[previous] >= params.release_p:
            return previous
        return None
    return best if q[best] >= params.commit_p and can_commit else None


class Commitment:
    """``committed_point`` frame after frame (for offline tools; the selector keeps it per cell)."""

    def __init__(self, params: GoalParams) -> None:
        self.params = params
        self.point: int | None = None

    def update(
        self, probabilities: Array, origin: int | None = None, origin_known: bool = True
    ) -> int | None:
        self.point = committed_point(
            probabilities, self.point, self.params, origin, origin_known=origin_known
        )
        return self.point


def hedge(
    q: Array,
    points: Array,
    safe: Array,
    human_distance: Sequence[float],
    params: GoalParams,
    held: tuple[Array, float] | None = None,
) -> int | None:
    """Index of the safe point with the least expected time to the goal, less its safety credit,
    or None to keep to ``held`` (where the robot is going, and its distance to the person): a safe
    point first costs the way there too, T(held, s) + E_q[T(s, g)], against E_q[T(held, g)]."""
    to_goals = np.linalg.norm(safe[:, None, :] - points[None, :, :], axis=2) @ q / params.speed_m_s
    cost = to_goals - params.safety_weight * np.asarray(human_distance)
    if held is None:
        return int(np.argmin(cost))
    position, clearance = held
    cost = cost + np.linalg.norm(safe - position, axis=1) / params.speed_m_s
    stay = (
        float(np.linalg.norm(points - position, axis=1) @ q) / params.speed_m_s
        - params.safety_weight * clearance
    )
    best = int(np.argmin(cost))
    return best if cost[best] < stay else None
