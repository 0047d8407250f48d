"""Figures like the paper's: predicted vs real hand (Fig. 13), detection timelines (Figs. 15, 18,
20) and the robot's motion (Figs. 16–17, 19, 21) for one trial, as PNGs (matplotlib, headless)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # headless: no display on CI or over SSH
import matplotlib.pyplot as plt

PAIRS = (("STA", "STB"), ("STC", "STD"), ("STE", "STF"))
STYLE: tuple[dict[str, Any], ...] = (
    {"color": "tab:blue", "linewidth": 2.0},
    {"color": "tab:red", "linewidth": 1.4, "linestyle": "--"},
)


def save_axes(
    fig: Any, ax: Any, ylabel: str, out: Path, xlabel: str = "time since the trial's start (s)"
) -> Path:
    """Labelled, legend and grid on, saved, closed."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def prediction_figure(
    t: Sequence[float],
    real: Sequence[float],
    predicted: Sequence[float],
    horizon_s: float,
    axis: str,
    out: Path,
) -> Path:
    """Fig. 13: one axis of the real hand and of its prediction (plotted at the time it is for)."""
    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot(t, real, label="real hand", color="black")
    ax.plot(
        [x + horizon_s for x in t], predicted, label=f"predicted, {horizon_s:.2f} s ahead", color="tab:red"
    )
    return save_axes(fig, ax, f"hand {axis} (m)", out)


def _steps(timeline: list[dict[str, Any]], end_t: float) -> tuple[list[float], list[int]]:
    ts, ps = [], []
    for i, d in enumerate(timeline):
        nxt = timeline[i + 1]["t"] if i + 1 < len(timeline) else end_t
        ts += [d["t"], nxt]
        ps += [d["point"], d["point"]]
    return ts, ps


def detection_figure(
    trials: dict[str, dict[str, Any]], pair: tuple[str, str], end_t: float, out: Path
) -> Path:
    """Figs. 15/18/20: the point each strategy decided, over the trial."""
    fig, ax = plt.subplots(figsize=(8, 3.5))
    for style, name in zip(STYLE, pair, strict=True):
        if name in trials:
            ts, ps = _steps(trials[name]["timeline"], end_t)
            ax.plot(ts, ps, label=name, **style)
    return save_axes(fig, ax, "detected point", out)


def robot_figure(trials: dict[str, dict[str, Any]], pair: tuple[str, str], end_t: float, out: Path) -> Path:
    """Figs. 16–17/19/21: the robot's segments — at rest on a point, or travelling between two;
    a segment that did not arrive (preempted, stopped) is drawn ending half way."""
    fig, ax = plt.subplots(figsize=(8, 3.5))
    for style, name in zip(STYLE, pair, strict=True):
        if name not in trials:
            continue
        trial = trials[name]
        first = trial["timeline"][0]["point"] if trial["timeline"] else None
        ts: list[float] = [0.0]
        ps: list[float] = [float(first) if first is not None else float("nan")]
        for seg in trial["segments"]:
            ts.append(seg["start_t"])
            ps.append(ps[-1])
            end = seg["end_t"] if seg["end_t"] is not None else end_t
            ts.append(end)
            ps.append(
                float(seg["to_point"]) if seg["outcome"] == "arrived" else (ps[-1] + seg["to_point"]) / 2
            )
        ts.append(end_t)
        ps.append(ps[-1])
        ax.plot(
            ts, ps, label=f"{name} (Tr {trial['Tr']:.2f} s)" if trial["Tr"] is not None else name, **style
        )
    return save_axes(fig, ax, "robot at / towards point", out)


def trial_figures(trials: dict[str, dict[str, Any]], end_t: float, out: Path, mode: str) -> list[Path]:
    """Detection and robot figures of one trial for each pair of strategies."""
    out.mkdir(parents=True, exist_ok=True)
    made = []
    for pair in PAIRS:
        tag = f"{pair[0].lower()}-{pair[1].lower()}-{mode}"
        made.append(detection_figure(trials, pair, end_t, out / f"detection-{tag}.png"))
        made.append(robot_figure(trials, pair, end_t, out / f"robot-{tag}.png"))
    return made
