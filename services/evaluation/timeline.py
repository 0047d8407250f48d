"""``hapticflow timeline``: when each strategy changes its decision along one recorded trial.

The trial's frames go through the predictor and selector cores as the services' settings describe
them (``chain.Chain``: ``config/*.toml``, then the flags given; the goal belief on for STG and STGS),
in one process, exactly as the services chain them with no frame dropped. Every change of decided
point is listed with its time since the trial's first frame
(the paper's §VI-A.2 times count from its own recording start, so compare intervals, not offsets).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from services.dataio.sessions import load_session
from services.evaluation.chain import Chain, ServiceArgs
from services.selector.commitments import Commitments


@dataclass(frozen=True)
class Change:
    t_s: float
    frame: int
    point: int
    kind: str
    rule: str


def timeline(
    session: Path, trial: int, strategies: list[str], args: ServiceArgs | None = None
) -> dict[str, Any]:
    chain = Chain(ServiceArgs.for_strategies(set(strategies), **vars(args or ServiceArgs())))
    loaded = load_session(session)
    info = next((t for t in loaded.trials if t.trial == trial), None)
    if info is None:
        raise ValueError(f"{session} has no trial {trial} (trials {[t.trial for t in loaded.trials]})")
    frames = [f for f in loaded.frames if f.trial == trial]
    core = chain.predictor_core()
    predictions = [core.step(f.cell, f.session, f.trial, f.stamp, f.hand, f.hand_velocity) for f in frames]
    out: dict[str, Any] = {
        "session": str(session),
        "trial": trial,
        "from_point": info.from_point,
        "to_point": info.to_point,
        "model": chain.predictor.model,
        "duration_s": frames[-1].stamp - frames[0].stamp,
        "strategies": {},
    }
    for name in strategies:
        beliefs, commitments = chain.beliefs(), Commitments()
        changes: list[Change] = []
        for k, (f, p) in enumerate(zip(frames, predictions, strict=True)):
            d = chain.decide(name, f, chain.prediction_message(f, p, beliefs), commitments)
            if not changes or changes[-1].point != d.point:
                changes.append(Change(f.stamp - frames[0].stamp, k, d.point, d.kind, d.rule))
        out["strategies"][name] = [asdict(c) for c in changes]
    return out


def table(result: dict[str, Any]) -> str:
    lines = [
        f"trial {result['trial']} ({result['from_point']}→{result['to_point']}, "
        f"{result['duration_s']:.2f} s, predictor {result['model']})"
    ]
    for name, changes in result["strategies"].items():
        steps = ", ".join(
            f"{c['point']}{'(safe)' if c['kind'] == 'safe' else ''} at {c['t_s']:.2f} s" for c in changes
        )
        lines.append(f"{name}: {steps}")
    return "\n".join(lines)
