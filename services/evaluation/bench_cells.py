"""``hapticflow bench cells``: how many cells one predictor process serves at 34 Hz.

A router and one predictor process (``--cell '*'``, the default model) are started on a free
port. This process plays N cells at once: every 1/34 s it publishes one tracker frame per cell
(real and synthetic motion from the bundled sessions, each cell at another point of it) and
times each prediction from the frame's publication to its arrival here (one machine, one clock).
Stamps (session time) carry the recorded tracker's timing jitter by default (``stamps =
"tracker"``: each frame's offset from the nominal 34 Hz grid, taken from the bundled synthetic
sessions, ±2 ms); ``"regular"`` stamps every frame exactly on the grid, which the GP kernel
handles faster (it reuses a transition while the time step repeats).
N grows step by step; a step passes when every frame got its prediction and the p99 latency is
below one frame period (29.4 ms). ``max_cells`` is the largest passing N.
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from schemas import keys
from schemas.codec import DecodeError, decode, encode
from schemas.messages import HandPrediction, TrackerFrame
from schemas.timing import FRAME_PERIOD_S
from services.dataio.sessions import bundled_sessions, load_session
from services.evaluation.procstat import cpu_seconds
from services.runtime import Node, ServiceSettings
from services.runtime.node import Publisher
from services.stack import Stack, free_endpoint

FRAME_S = FRAME_PERIOD_S
BUDGET_MS = FRAME_S * 1e3
STEPS = (10, 25, 50, 75, 100, 125, 150, 200, 250, 300)


class CellPlayer:
    """Publishes frames for many cells and collects the predictor's answers.

    Every 1/34 s it builds, validates and publishes one frame per cell, in cell order (the
    frames of a tick leave over a few ms). It shares the predictor's 2-core machine, so answers
    are kept as bytes with their arrival time and decoded after the step.
    """

    def __init__(self, endpoint: str, motion: np.ndarray, jitter: np.ndarray) -> None:
        self.node = Node("bench_cells", ServiceSettings(cell="*", connect=[endpoint]))
        self.motion = motion
        self.jitter = jitter
        self.publishers: dict[str, Publisher[TrackerFrame]] = {}
        self.seq: dict[str, int] = {}
        self.answers: list[tuple[bytes, float]] = []
        self.node.subscribe_raw(keys.PREDICTOR_HAND.key("*"), self._on_answer)

    def _on_answer(self, _key: str, payload: bytes, recv_wall: float) -> None:
        self.answers.append((payload, recv_wall))

    def frames(self, cells: int, tick: int) -> Iterator[tuple[Publisher[TrackerFrame], bytes]]:
        """One tick's frames, one per cell, validated and encoded as they are asked for."""
        for c in range(cells):
            cell = f"bench{c}"
            pub = self.publishers.get(cell)
            if pub is None:
                pub = self.publishers[cell] = self.node.publisher(keys.TRACKER_FRAME, cell)
            seq = self.seq.get(cell, 0)
            self.seq[cell] = seq + 1
            hand = self.motion[(tick + 37 * c) % len(self.motion)]
            frame = TrackerFrame(
                cell=cell,
                seq=seq,
                frame_seq=seq,
                stamp=tick * FRAME_S + float(self.jitter[(tick + 37 * c) % len(self.jitter)]),
                session="bench",
                trial=0,
                hand=(float(hand[0]), float(hand[1]), float(hand[2])),
            )
            yield pub, encode(frame)

    def run_step(self, cells: int, seconds: float, first_tick: int) -> dict[str, Any]:
        ticks = int(seconds / FRAME_S)
        self.answers.clear()
        start = time.time()
        for k in range(ticks):
            while (remaining := start + k * FRAME_S - time.time()) > 0:
                self.node.poll(min(remaining, 0.005))
            for pub, payload in self.frames(cells, first_tick + k):
                pub.put_raw(payload)
        deadline = time.time() + 2.0
        while len(self.answers) < ticks * cells and time.time() < deadline:
            self.node.poll(0.01)
        latencies, invalid = [], 0
        for payload, recv_wall in self.answers:
            try:
                latencies.append((recv_wall - decode(payload, HandPrediction).frame_wall) * 1e3)
            except DecodeError:
                invalid += 1
        warm = int(len(latencies) * 0.15)  # the first second: new cells warm up
        lat = np.array(latencies[warm:]) if len(latencies) > warm else np.array([np.inf])
        return {
            "cells": cells,
            "frames": ticks * cells,
            "answered": len(latencies),
            "invalid_answers": invalid,
            "p50_ms": float(np.percentile(lat, 50)),
            "p99_ms": float(np.percentile(lat, 99)),
            "max_ms": float(lat.max()),
        }

    def close(self) -> None:
        self.node.close()


def tracker_jitter(regular: bool = False) -> np.ndarray:
    """Offsets of recorded frames from the nominal 34 Hz grid, s (all zero if ``regular``)."""
    if regular:
        return np.zeros(1)
    offsets = []
    for path in bundled_sessions():
        if not path.name.startswith("synthetic"):  # the real reaches were resampled: no jitter
            continue
        stamps = np.array([f.stamp for f in load_session(path).frames])
        grid = stamps[0] + np.arange(len(stamps)) * FRAME_S
        offsets.append(stamps - grid - np.median(stamps - grid))
    jitter = np.concatenate(offsets)
    return jitter[np.abs(jitter) < 0.25 * FRAME_S]  # within a trial; a new trial restarts the grid


def bench(
    seconds: float = 6.0, model: str | None = None, stamps: str = "tracker", goal_belief: bool = False
) -> dict[str, Any]:
    if stamps not in ("tracker", "regular"):
        raise ValueError(f"stamps must be 'tracker' or 'regular', got {stamps!r}")
    motion = np.vstack([np.array([f.hand for f in load_session(p).frames]) for p in bundled_sessions()])
    jitter = tracker_jitter(regular=stamps == "regular")
    steps: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="hapticflow-cells-") as tmp, Stack(Path(tmp)) as stack:
        endpoint = free_endpoint()
        stack.start("router", "router", "--listen", endpoint)
        args = ["--connect", endpoint, "--cell", "*"] + (["--model", model] if model else [])
        args += ["--goal-belief"] if goal_belief else []
        predictor = stack.start("predictor", "predictor", *args)
        player = CellPlayer(endpoint, motion, jitter)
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
                cpu_before, wall_before = cpu_seconds(predictor.pid), time.monotonic()
                result = player.run_step(cells, seconds, tick)
                cpu_after = cpu_seconds(predictor.pid)
                result["predictor_cpu_pct"] = (
                    None
                    if cpu_before is None or cpu_after is None
                    else 100.0 * (cpu_after - cpu_before) / (time.monotonic() - wall_before)
                )
                tick += int(seconds / FRAME_S)
                result["passed"] = bool(
                    result["answered"] == result["frames"] and result["p99_ms"] < BUDGET_MS
                )
                steps.append(result)
                print(
                    f"{cells:4d} cells: p50 {result['p50_ms']:.2f} ms, p99 {result['p99_ms']:.2f} ms, "
                    f"{result['answered']}/{result['frames']} answered, "
                    f"predictor CPU {result['predictor_cpu_pct'] or float('nan'):.0f} % of a core",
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
        "stamps": stamps,
        "seconds_per_step": seconds,
        "steps": steps,
    }
