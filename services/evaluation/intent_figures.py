"""intent-eval's figures: accuracy over the reach per method, and one trial's belief over time
above each method's decision timeline (PNG, matplotlib headless)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # headless: no display on CI or over SSH
import matplotlib.pyplot as plt
import numpy as np

from services.evaluation.intent import IntentTrial, Points, TrialDecisions, reach_of


def accuracy_figure(result: Mapping[str, Any], out: Path) -> Path:
    """Accuracy against the fraction of the reach, a line per method."""
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    methods = dict.fromkeys(r["method"] for r in result["results"])
    for method in methods:
        rows = [r for r in result["results"] if r["method"] == method]
        ax.plot([r["fraction"] for r in rows], [r["accuracy"] for r in rows], marker="o", label=method)
    ax.set_xlabel("fraction of the reach (onset to the trial's last sample)")
    ax.set_ylabel(f"right on the final point ({result['trials']} trials)")
    ax.set_ylim(0, 1.05)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def belief_figure(
    trial: IntentTrial, decided: TrialDecisions, points: Points, out: Path, shown: int = 4
) -> Path:
    """The probabilities of the final point, the other most probable points and "not reaching"
    over the trial, and below them each method's decision (a step per change; none: blank)."""
    t = trial.t - trial.t[0]
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7.5, 6.0), sharex=True, height_ratios=(3, 2))
    final = points.ids.index(trial.final_point)
    peak = decided.belief[:, :-1].max(axis=0)
    others = [i for i in np.argsort(peak)[::-1] if i != final][: shown - 1]
    top.plot(t, decided.belief[:, final], linewidth=2.2, label=f"point {trial.final_point} (final)")
    for i in others:
        top.plot(t, decided.belief[:, i], linewidth=1.0, label=f"point {points.ids[i]}")
    top.plot(t, decided.belief[:, -1], color="grey", linestyle="--", label="not reaching")
    onset = reach_of(trial).onset_s - trial.t[0]
    for ax in (top, bottom):
        ax.axvline(onset, color="black", linewidth=0.8, linestyle=":")
        ax.grid(alpha=0.3)
    top.set_ylabel("probability")
    top.legend(fontsize=8, loc="center left")
    top.set_title(f"{trial.name}: {trial.from_point}→{trial.final_point}, the reach's onset dotted")
    for method, decisions in decided.decisions.items():
        values = [np.nan if d is None else float(d) for d in decisions]
        bottom.step(t, values, where="post", label=method)
    bottom.set_ylabel("point decided")
    bottom.set_xlabel("time since the trial's start (s)")
    bottom.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def figures(
    result: Mapping[str, Any],
    trials: Sequence[IntentTrial],
    timelines: Sequence[TrialDecisions],
    points: Points,
    out_dir: Path,
) -> list[Path]:
    """The accuracy figure, and the belief figure of the first trial from 2 to 11 (else the first)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    written = [accuracy_figure(result, out_dir / "intent-accuracy.png")]
    if trials:
        pick = next((i for i, tr in enumerate(trials) if (tr.from_point, tr.final_point) == (2, 11)), 0)
        tr = trials[pick]
        name = f"intent-belief-{tr.from_point}-{tr.final_point}.png"
        written.append(belief_figure(tr, timelines[pick], points, out_dir / name))
    return written
