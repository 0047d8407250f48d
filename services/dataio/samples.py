"""A tracker's readings in plain values, and a recorded session's items."""

from __future__ import annotations

from dataclasses import dataclass

from schemas.messages import Quat, TrackerFrame, TrialInfo, Vec3


@dataclass(frozen=True)
class TrackerSample:
    """One tracker reading in plain values (what a live source yields)."""

    t: float
    hand: Vec3
    hand_velocity: Vec3 | None = None
    head_position: Vec3 | None = None
    head_orientation: Quat | None = None
    gaze_direction: Vec3 | None = None


@dataclass(frozen=True)
class SessionEvent:
    """A recorded session item: a ``TrialInfo`` or a ``TrackerFrame`` with its stored bytes."""

    message: TrackerFrame | TrialInfo
    payload: bytes


def frame_from_sample(
    sample: TrackerSample, *, cell: str, seq: int, session: str, trial: int, stamp: float | None = None
) -> TrackerFrame:
    return TrackerFrame(
        cell=cell,
        seq=seq,
        frame_seq=seq,
        stamp=sample.t if stamp is None else stamp,
        session=session,
        trial=trial,
        hand=sample.hand,
        hand_velocity=sample.hand_velocity,
        head_position=sample.head_position,
        head_orientation=sample.head_orientation,
        gaze_direction=sample.gaze_direction,
    )
