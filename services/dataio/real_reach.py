"""Real human reaches (kinesis, MIT) mapped onto the cockpit's start→end pairs.

For each chosen recording: the outbound reach is cut from movement onset (speed above 5 % of
its peak, before the peak) to the grasp (the sample farthest from the start). A similarity
transform maps the reach's start onto point A and its grasp onto point B: uniform scale
s = |B−A| / |grasp−start|, the smallest rotation taking one direction onto the other, and a
translation. Space is scaled by s and time by √s, so the real speed profile's shape, the path's
curvature and the tracker's own noise are kept while peak speeds stay human for the longer
cockpit distances (duration ∝ √distance, the usual reach scaling). The rest before the reach and
the hold after it are the recording's own still samples around onset and grasp, mirrored back
and forth to fill 5–7 s and ~5 s (no synthetic motion is added). Samples are taken at 34 Hz by
nearest neighbour, so the noise is the recording's. Dropouts the importer found stay dropouts.
The kinesis data has no gaze or head pose: these trials carry none.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from schemas.scene import Scene
from services.dataio.importer import ImportReport, ReachTrial, read_kinesis
from services.dataio.samples import TrackerSample
from services.dataio.sessions import FRAME_PERIOD_S, TrialRecord
from services.dataio.synthetic import TRAJECTORIES

REST_S = (5.0, 7.0)
HOLD_S = 5.0


def rotation_between(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The smallest rotation matrix taking direction u onto direction v (Rodrigues)."""
    u, v = u / np.linalg.norm(u), v / np.linalg.norm(v)
    axis = np.cross(u, v)
    s, c = np.linalg.norm(axis), float(np.dot(u, v))
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        perp = np.cross(u, [1.0, 0.0, 0.0] if abs(u[0]) < 0.9 else [0.0, 1.0, 0.0])
        perp /= np.linalg.norm(perp)
        return 2 * np.outer(perp, perp) - np.eye(3)
    k = axis / s
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + s * kx + (1 - c) * kx @ kx


def outbound(trial: ReachTrial) -> tuple[int, int]:
    """Indices of movement onset and grasp in a reach-to-grasp trial."""
    xyz, t = trial.xyz, trial.t
    dist = np.linalg.norm(xyz - xyz[0], axis=1)
    grasp = int(np.argmax(dist))
    speed = np.linalg.norm(np.gradient(xyz, t, axis=0), axis=1)
    kernel = np.ones(5) / 5
    speed = np.convolve(speed, kernel, mode="same")
    peak = int(np.argmax(speed[: grasp + 1]))
    threshold = 0.05 * speed[peak]
    onset = peak
    while onset > 0 and speed[onset] > threshold:
        onset -= 1
    return onset, grasp


def _mirror_fill(t: np.ndarray, xyz: np.ndarray, duration: float) -> tuple[np.ndarray, np.ndarray]:
    """Extend a still segment to ``duration`` by playing it forward and backward in turn."""
    if len(t) < 2:
        return np.array([0.0, duration]), np.vstack([xyz[0], xyz[0]])
    seg_t, seg = t - t[0], xyz
    step = seg_t[-1] + (t[1] - t[0])
    if step <= 0:
        raise ValueError("times must increase")
    out_t, out_x, clock, forward = [], [], 0.0, True
    while clock < duration:
        part = seg if forward else seg[::-1]
        out_t.append(seg_t + clock)
        out_x.append(part)
        clock += step
        forward = not forward
    return np.concatenate(out_t), np.vstack(out_x)


def map_reach(trial: ReachTrial, a: np.ndarray, b: np.ndarray, rest_s: float) -> np.ndarray:
    """(N, 4) rows t, x, y, z of the mapped trial at the recording's rate, before resampling."""
    onset, grasp = outbound(trial)
    q0, q1 = trial.xyz[onset], trial.xyz[grasp]
    scale = float(np.linalg.norm(b - a) / np.linalg.norm(q1 - q0))
    rot = rotation_between(q1 - q0, b - a)
    time_scale = math.sqrt(scale)

    def to_cockpit(points: np.ndarray) -> np.ndarray:
        return (points - q0) @ rot.T * scale + a

    still_before = trial.xyz[: onset + 1]
    still_t = trial.t[: onset + 1] * time_scale
    # Fill starting at the onset sample going back in time, then flip it so it ends at onset.
    rest_t, rest_x = _mirror_fill(still_t, still_before[::-1], rest_s)
    rest_x = rest_x[::-1]
    reach_t = (trial.t[onset : grasp + 1] - trial.t[onset]) * time_scale + rest_t[-1]
    reach_x = trial.xyz[onset : grasp + 1]
    tail = trial.xyz[grasp : min(grasp + 8, len(trial.xyz))]
    tail_t = (trial.t[grasp : grasp + len(tail)] - trial.t[grasp]) * time_scale
    hold_t, hold_x = _mirror_fill(tail_t, tail, HOLD_S)
    hold_t = hold_t + reach_t[-1] + FRAME_PERIOD_S
    t = np.concatenate([rest_t[:-1], reach_t, hold_t])
    xyz = np.vstack([rest_x[:-1], reach_x, hold_x])
    order = np.argsort(t, kind="stable")
    return np.column_stack([t[order], to_cockpit(xyz[order])])


def resample_nearest(rows: np.ndarray, period: float = FRAME_PERIOD_S) -> np.ndarray:
    """Nearest recorded sample at each 34 Hz tick; ticks with no sample within a period are dropouts."""
    t = rows[:, 0]
    ticks = np.arange(0.0, t[-1], period)
    idx = np.clip(np.searchsorted(t, ticks), 1, len(t) - 1)
    nearer = np.where(np.abs(t[idx - 1] - ticks) <= np.abs(t[idx] - ticks), idx - 1, idx)
    keep = np.abs(t[nearer] - ticks) <= period
    return np.column_stack([ticks[keep], rows[nearer[keep], 1:]])


def choose_trials(trials: list[ReachTrial], count: int) -> list[ReachTrial]:
    """The cleanest recordings: long enough still phases and the fewest gaps, deterministic."""

    def gaps(tr: ReachTrial) -> float:
        return float(np.sum(np.diff(tr.t) > 1.5 / 85.0))

    usable = [tr for tr in trials if len(tr.t) > 60 and outbound(tr)[0] >= 5]
    return sorted(usable, key=lambda tr: (gaps(tr), tr.trial))[:count]


def real_reach_trials(scene: Scene, source: Path, seed: int) -> tuple[list[TrialRecord], ImportReport]:
    trials, report = read_kinesis(source)
    rng = np.random.default_rng(seed)
    chosen = choose_trials(trials, len(TRAJECTORIES))
    records = []
    for (start, end), trial in zip(TRAJECTORIES, chosen, strict=True):
        a, b = np.array(scene.point(start).position), np.array(scene.point(end).position)
        rows = resample_nearest(map_reach(trial, a, b, float(rng.uniform(*REST_S))))
        samples = [
            TrackerSample(
                t=float(r[0]), hand=(round(float(r[1]), 6), round(float(r[2]), 6), round(float(r[3]), 6))
            )
            for r in rows
        ]
        records.append(
            TrialRecord(
                samples,
                start,
                end,
                "kinesis-cc25",
                f"kinesis rtgData.txt trial {trial.trial} (real reach, similarity-mapped)",
            )
        )
    return records, report
