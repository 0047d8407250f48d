"""How an evaluation's trial records are grouped: by the speed profile the robot kept, and by
strategy in the report's order. The report's tables and the figures both group so, from here."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from services.selector.core import ORACLE

Trial = dict[str, Any]
BEYOND = ("STA", "STB", "STC", "STD", "STE", "STF", "STV", "STG", "STGS", "STW")  # the summary table's rows
PAPER_PROFILE = "paper"


def profile_of(trial: Trial) -> str:
    """The speed profile a trial's robot kept; records from before profiles kept the paper's."""
    return str(trial.get("speed_profile") or PAPER_PROFILE)


def strategy_order(trials: Sequence[Trial]) -> list[str]:
    """The strategies that ran, the report's order first (others by name); ORC is not one."""
    ran = {str(t["strategy"]) for t in trials} - {ORACLE}
    return [s for s in BEYOND if s in ran] + sorted(ran - set(BEYOND))
