"""A setting's score for ``hapticflow tune``: its trials' mean of one metric (pure).

``Td`` and ``Tr`` (earlier is better) count a trial that never got there as the whole trial: its
duration, the time it gave the strategy and the robot. ``Dh`` (the mean distance of the prop from
the person; larger is safer) is taken over the trials that have it. ``min_dh``, when given, makes a
setting whose mean ``Dh`` is below it infeasible, whatever its score.
"""

from __future__ import annotations

import statistics
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from enum import StrEnum
from typing import Any


class Objective(StrEnum):
    TD = "Td"
    TR = "Tr"
    DH = "Dh"

    @property
    def minimised(self) -> bool:
        return self is not Objective.DH


@dataclass(frozen=True)
class Score:
    value: float  # the objective's mean over the trials
    loss: float  # what the search minimises: value, or −value for Dh
    dh: float | None  # mean Dh over the trials that have it
    shortfall: float  # m the mean Dh is below the floor (≤ 0: feasible; 0 without a floor)
    trials: int
    missed: int  # trials without the objective's metric (counted as their duration for Td/Tr)

    @property
    def feasible(self) -> bool:
        return self.shortfall <= 0


def score(
    trials: Sequence[Mapping[str, Any]],
    durations: Sequence[float],
    objective: Objective,
    min_dh: float | None = None,
) -> Score | None:
    """``trials``' metrics (one mapping each) with each trial's duration in s; None: no trials."""
    if not trials:
        return None
    if len(durations) != len(trials):
        raise ValueError(f"{len(trials)} trials but {len(durations)} durations")
    dhs = [t["Dh"] for t in trials if t.get("Dh") is not None]
    dh = statistics.fmean(dhs) if dhs else None
    name = objective.value
    if objective.minimised:
        values = [t[name] if t.get(name) is not None else d for t, d in zip(trials, durations, strict=True)]
        missed = sum(t.get(name) is None for t in trials)
    else:
        values, missed = dhs, len(trials) - len(dhs)
    if not values:
        return None
    value = statistics.fmean(values)
    if min_dh is None:
        shortfall = 0.0
    else:  # no Dh at all falls short by more than any Dh could
        shortfall = min_dh - dh if dh is not None else 1.0 + abs(min_dh)
    return Score(value, value if objective.minimised else -value, dh, shortfall, len(trials), missed)
