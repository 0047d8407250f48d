"""Per-hop latency from the wall times every derived message carries (one clock per machine).

Hops, matched by (cell, ``frame_seq``): tracker→predictor = prediction received − frame
published; predictor→selector = decision published − prediction published (the decision's own
time included: the selector does not stamp when the prediction reached it); selector→executor =
robot state's input received − decision published; end to end = robot state published − frame
published. The recorder keeps one ``HopClock`` per trial; ``hop_latencies`` reads a recording.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from schemas.messages import HandPrediction, Message, RobotState, TargetDecision

HOPS = ("tracker->predictor", "predictor->selector", "selector->executor", "end_to_end")
Key = tuple[str, int]


@dataclass
class HopClock:
    tracker_predictor: list[float] = field(default_factory=list)
    end_to_end: list[float] = field(default_factory=list)
    prediction_pub: dict[Key, float] = field(default_factory=dict)
    decision_pub: dict[Key, float] = field(default_factory=dict)
    state_recv: dict[Key, float] = field(default_factory=dict)

    def add(self, m: Message) -> None:
        if isinstance(m, HandPrediction):
            self.prediction_pub[(m.cell, m.frame_seq)] = m.pub_wall
            self.tracker_predictor.append(m.recv_wall - m.frame_wall)
        elif isinstance(m, TargetDecision):
            self.decision_pub[(m.cell, m.frame_seq)] = m.pub_wall
        elif isinstance(m, RobotState):
            self.state_recv[(m.cell, m.frame_seq)] = m.recv_wall
            self.end_to_end.append(m.pub_wall - m.frame_wall)

    def samples(self) -> dict[str, list[float]]:
        """Seconds per hop (messages may have come in any order)."""

        def between(sent: dict[Key, float], got: dict[Key, float]) -> list[float]:
            return [got[k] - sent[k] for k in got if k in sent]

        return {
            "tracker->predictor": list(self.tracker_predictor),
            "predictor->selector": between(self.prediction_pub, self.decision_pub),
            "selector->executor": between(self.decision_pub, self.state_recv),
            "end_to_end": list(self.end_to_end),
        }


def hop_latencies(messages: Iterable[Message]) -> dict[str, list[float]]:
    clock = HopClock()
    for m in messages:
        clock.add(m)
    return clock.samples()


def summarise(samples: dict[str, list[float]]) -> dict[str, dict[str, float]]:
    """p50/p99/max in ms (and n) per hop with samples."""
    out = {}
    for name, values in samples.items():
        if values:
            ms = np.asarray(values, dtype=float) * 1e3
            out[name] = {
                "n": float(len(ms)),
                "p50_ms": float(np.percentile(ms, 50)),
                "p99_ms": float(np.percentile(ms, 99)),
                "max_ms": float(ms.max()),
            }
    return out
