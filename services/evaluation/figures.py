"""Figures like the paper's: predicted vs real hand (Fig. 13), detection timelines (Figs. 15, 18,
20) and the robot's motion (Figs. 16–17, 19, 21) for one trial; and the person's wait per strategy
(beyond the paper). PNGs (matplotlib, headless)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # headless: no display on CI or over SSH
import matplotlib.pyplot as plt
from matplotlib.patches import Patch

from services.evaluation.groups import profile_of, strategy_order
from services.selector.core import ORACLE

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


MODE_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:purple")


def wait_figure(records: Sequence[dict[str, Any]], out_path: Path, profile: str) -> Path:
    """The person's wait (Tr − the hand's arrival) per strategy and executor mode in one speed
    profile: a box and its trials as dots; ORC, the oracle, set apart and hatched (a reference)."""
    kept = [r for r in records if profile_of(r) == profile]
    modes = sorted({str(r["executor_mode"]) for r in kept})
    groups = strategy_order(kept) + ([ORACLE] if any(r["strategy"] == ORACLE for r in kept) else [])
    width = 0.8 / max(len(modes), 1)
    fig, ax = plt.subplots(figsize=(max(6.0, 1.1 * len(groups) + 2), 4.0))
    centres, labels = [], []
    for g, strategy in enumerate(groups):
        oracle = strategy == ORACLE
        centre = g + (0.6 if oracle else 0.0)  # a gap before the reference
        without = 0
        for m, mode in enumerate(modes):
            chosen = [r for r in kept if r["strategy"] == strategy and r["executor_mode"] == mode]
            waits = [float(r["wait_s"]) for r in chosen if r.get("wait_s") is not None]
            without += len(chosen) - len(waits)
            if not waits:
                continue
            x = centre + (m - (len(modes) - 1) / 2) * width
            color = MODE_COLORS[m % len(MODE_COLORS)]
            box = ax.boxplot(
                waits, positions=[x], widths=width * 0.8, patch_artist=True, showfliers=False,
                medianprops={"color": "black"},
            )  # fmt: skip
            for patch in box["boxes"]:
                patch.set_facecolor(color)
                patch.set_alpha(0.45 if oracle else 0.6)
                patch.set_hatch("//" if oracle else "")
            # the trials themselves, spread across the box so that equal waits stay visible
            spread = [x + width * 0.3 * ((i % 5) / 4 - 0.5) for i in range(len(waits))]
            ax.scatter(spread, waits, s=10, color=color, edgecolor="black", linewidth=0.4, zorder=3)
        centres.append(centre)
        name = "ORC\n(oracle)" if oracle else strategy
        labels.append(f"{name}\n†{without}" if without else name)
    if groups and groups[-1] == ORACLE and len(groups) > 1:
        ax.axvline(len(groups) - 1 - 0.2, color="grey", linestyle=":", linewidth=1.0)
    zero = ax.axhline(0.0, color="black", linestyle="--", linewidth=1.0)
    ax.set_xticks(centres, labels)
    ax.set_xlim(-0.7, (centres[-1] if centres else 0.0) + 0.7)
    handles: list[Any] = [
        Patch(facecolor=MODE_COLORS[m % len(MODE_COLORS)], alpha=0.6, label=mode)
        for m, mode in enumerate(modes)
    ]
    handles.append(zero)
    zero.set_label("0: the prop is there when the hand arrives")
    if ORACLE in groups:
        handles.append(Patch(facecolor="white", edgecolor="black", hatch="//", label="ORC: a reference"))
    if not any(r.get("wait_s") is not None for r in kept):
        ax.text(0.5, 0.5, "no trial has a wait", transform=ax.transAxes, ha="center", va="center")
    ax.set_title(f"The person's wait, speed profile {profile} (†n: trials without a wait)")
    ax.set_ylabel("wait: Tr − the hand's arrival (s)")
    ax.legend(handles=handles, fontsize=8)
    ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    out_path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_path, dpi=110)
    plt.close(fig)
    return out_path
