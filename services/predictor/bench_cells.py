"""``hapticflow bench cells``: how many cells one predictor process serves at 34 Hz.

A router and one predictor process (``--cell '*'``, the default model) are started on a free
port. This process plays N cells at once: every 1/34 s it publishes one tracker frame per cell
(real and synthetic motion from the bundled sessions, each cell at another point of it) and
times each prediction from the frame's publication to its arrival here (one machine, one clock).
N grows step by step; a step passes when every frame got its prediction and the p99 latency is
below one frame period (29.4 ms). ``max_cells`` is the largest passing N.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from schemas import keys
from schemas.messages import HandPrediction, TrackerFrame
from services.runtime import Node, Received, ServiceSettings
from services.runtime.node import Publisher
from services.stack import Stack, free_endpoint
from services.tracker_bridge.sessions import bundled_sessions, load_session

FRAME_S = 1.0 / 34.0
BUDGET_MS = FRAME_S * 1e3
STEPS = (10, 25, 50, 75, 100, 125, 150, 200, 250, 300)


class CellPlayer:
    """Publishes frames for many cells and collects the predictor's answers."""

    def __init__(self, endpoint: str, motion: np.ndarray) -> None:
        self.node = Node("bench_cells", ServiceSettings(cell="*", connect=[endpoint]))
        self.motion = motion
        self.publishers: dict[str, Publisher[Any]] = {}
        self.seq: dict[str, int] = {}
        self.latencies: list[float] = []
        self.answered = 0
        self.node.subscribe(keys.PREDICTOR_HAND, self._on_prediction)

    def _on_prediction(self, p: HandPrediction, received: Received) -> None:
        self.answered += 1
        self.latencies.append((received.recv_wall - p.frame_wall) * 1e3)

    def publish_tick(self, cells: int, tick: int) -> None:
        for c in range(cells):
            cell = f"bench{c}"
            pub = self.publishers.get(cell)
            if pub is None:
                pub = self.publishers[cell] = self.node.publisher(keys.TRACKER_FRAME, cell)
            seq = self.seq.get(cell, 0)
            self.seq[cell] = seq + 1
            hand = self.motion[(tick + 37 * c) % len(self.motion)]
            pub.put(
                TrackerFrame(
                    cell=cell,
                    seq=seq,
                    frame_seq=seq,
                    stamp=tick * FRAME_S,
                    session="bench",
                    trial=0,
                    hand=(float(hand[0]), float(hand[1]), float(hand[2])),
                )
            )

    def run_step(self, cells: int, seconds: float, first_tick: int) -> dict[str, Any]:
        self.latencies.clear()
        self.answered = 0
        ticks = int(seconds / FRAME_S)
        start = time.time()
        for k in range(ticks):
            due = start + k * FRAME_S
            while (remaining := due - time.time()) > 0:
                self.node.poll(min(remaining, 0.005))
            self.publish_tick(cells, first_tick + k)
        deadline = time.time() + 2.0
        while self.answered < ticks * cells and time.time() < deadline:
            self.node.poll(0.01)
        warm = int(len(self.latencies) * 0.15)  # the first second: new cells warm up
        lat = np.array(self.latencies[warm:]) if len(self.latencies) > warm else np.array([np.inf])
        return {
            "cells": cells,
            "frames": ticks * cells,
            "answered": self.answered,
            "p50_ms": float(np.percentile(lat, 50)),
            "p99_ms": float(np.percentile(lat, 99)),
            "max_ms": float(lat.max()),
        }

    def close(self) -> None:
        self.node.close()


def bench(seconds: float = 6.0, model: str | None = None) -> dict[str, Any]:
    motion = np.vstack([np.array([f.hand for f in load_session(p).frames]) for p in bundled_sessions()])
    steps: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="hapticflow-cells-") as tmp, Stack(Path(tmp)) as stack:
        endpoint = free_endpoint()
        stack.start("router", "router", "--listen", endpoint)
        args = ["--connect", endpoint, "--cell", "*"] + (["--model", model] if model else [])
        stack.start("predictor", "predictor", *args)
        player = CellPlayer(endpoint, motion)
        try:
            alive: list[str] = []
            player.node.subscribe_liveliness(
                "hri/*/alive/predictor", lambda key, up: alive.append(key) if up else None
            )
            deadline = time.time() + 60
            while not alive and time.time() < deadline:
                player.node.poll(0.05)
            tick = 0
            for cells in STEPS:
                result = player.run_step(cells, seconds, tick)
                tick += int(seconds / FRAME_S)
                result["passed"] = bool(
                    result["answered"] == result["frames"] and result["p99_ms"] < BUDGET_MS
                )
                steps.append(result)
                print(
                    f"{cells:4d} cells: p50 {result['p50_ms']:.2f} ms, p99 {result['p99_ms']:.2f} ms, "
                    f"{result['answered']}/{result['frames']} answered",
                    flush=True,
                )
                if not result["passed"]:
                    break
        finally:
            player.close()
    passing = [int(s["cells"]) for s in steps if s["passed"]]
    return {
        "max_cells": max(passing) if passing else 0,
        "budget_ms": BUDGET_MS,
        "model": model or "default",
        "seconds_per_step": seconds,
        "steps": steps,
    }
