"""The (Tr, Dh) front: robot time against clearance, a point per strategy and executor mode.

Speed and safety pull apart; a strategy is *dominated* when another is both faster (lower mean
Tr) and safer (higher mean Dh). The check of issue 14: no paper strategy dominates STG or STGS.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # headless: no display on CI or over SSH
import matplotlib.pyplot as plt

PAPER = ("STA", "STB", "STC", "STD", "STE", "STF")
OURS = ("STV", "STG", "STGS")


@dataclass(frozen=True)
class Point:
    strategy: str
    mode: str
    tr: float  # mean Tr, s (trials that arrived)
    dh: float  # mean Dh, m


def _mean(values: Sequence[Any]) -> float:
    kept = [float(v) for v in values if v not in (None, "", "None") and math.isfinite(float(v))]
    return sum(kept) / len(kept) if kept else math.nan


def front_points(trials: Sequence[Mapping[str, Any]]) -> list[Point]:
    """Mean Tr and Dh per (strategy, executor mode) over the trial rows (``trials.csv``)."""
    groups: dict[tuple[str, str], list[Mapping[str, Any]]] = {}
    for t in trials:
        groups.setdefault((str(t["strategy"]), str(t["executor_mode"])), []).append(t)
    return [
        Point(s, m, _mean([t["Tr"] for t in rows]), _mean([t["Dh"] for t in rows]))
        for (s, m), rows in sorted(groups.items())
    ]


def dominating(points: Sequence[Point], strategy: str, mode: str) -> list[Point]:
    """The paper's strategies (same mode) both faster and safer than ``strategy``."""
    mine = next((p for p in points if (p.strategy, p.mode) == (strategy, mode)), None)
    if mine is None:
        return []
    return [
        p for p in points
        if p.mode == mode and p.strategy in PAPER and p.tr < mine.tr and p.dh > mine.dh
    ]  # fmt: skip


def front_figure(points: Sequence[Point], out: Path) -> Path:
    """Mean Tr against mean Dh, per mode: paper strategies as circles, ours as stars."""
    fig, ax = plt.subplots(figsize=(6.8, 4.6))
    markers = {"complete": "o", "preempt": "s"}
    for p in points:
        ours = p.strategy in OURS
        ax.scatter(
            p.tr, p.dh, marker="*" if ours else markers.get(p.mode, "o"), s=160 if ours else 50,
            color="tab:red" if ours else "tab:blue", alpha=1.0 if p.mode == "complete" else 0.5,
        )  # fmt: skip
        ax.annotate(
            f"{p.strategy} ({p.mode[0]})", (p.tr, p.dh), textcoords="offset points", xytext=(5, 4), fontsize=8
        )
    ax.set_xlabel("mean Tr, robot at the final point (s): lower is faster")
    ax.set_ylabel("mean Dh, prop to person (m): higher is safer")
    ax.set_title("Speed against safety (c: complete, p: preempt; ours starred)")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
