"""Per-hop latency from the wall times every derived message carries (one clock per machine).

Hops, matched by ``frame_seq``: tracker→predictor (prediction received − frame published),
tracker→selector (decision's input received − frame published), selector→executor (state's
input received − decision published), and end to end (robot state published − frame published).
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from schemas.messages import HandPrediction, Message, RobotState, TargetDecision


def hop_latencies(messages: Iterable[Message]) -> dict[str, list[float]]:
    predictions: dict[tuple[str, int], HandPrediction] = {}
    targets: dict[tuple[str, int], TargetDecision] = {}
    states: list[RobotState] = []
    for m in messages:
        if isinstance(m, HandPrediction):
            predictions[(m.cell, m.frame_seq)] = m
        elif isinstance(m, TargetDecision):
            targets[(m.cell, m.frame_seq)] = m
        elif isinstance(m, RobotState):
            states.append(m)
    hops: dict[str, list[float]] = {"selector->executor": [], "end_to_end": []}
    hops["tracker->predictor"] = [p.recv_wall - p.frame_wall for p in predictions.values()]
    hops["tracker->selector"] = [t.recv_wall - t.frame_wall for t in targets.values()]
    for s in states:
        target = targets.get((s.cell, s.frame_seq))
        if target is not None:
            hops["selector->executor"].append(s.recv_wall - target.pub_wall)
        hops["end_to_end"].append(s.pub_wall - s.frame_wall)
    return hops


def summarise(samples: dict[str, list[float]]) -> dict[str, dict[str, float]]:
    out = {}
    for name, values in samples.items():
        if values:
            ms = np.array(values) * 1e3
            out[name] = {
                "n": float(len(ms)),
                "p50_ms": float(np.percentile(ms, 50)),
                "p99_ms": float(np.percentile(ms, 99)),
                "max_ms": float(ms.max()),
            }
    return out
