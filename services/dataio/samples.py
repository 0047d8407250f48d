"""A tracker's readings in plain values, and a recorded session's items."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Final

from schemas.messages import Quat, TrackerFrame, TrialInfo, Vec3

# |stamp| of a session's messages and |t| of an imported sample, s: a tracker's clock counts from
# a boot or a start, and 1e9 s is 31 years of one. Past it a float cannot resolve a frame period
# (1e300 + 0.03 == 1e300) and a stamp stops moving (the live tracker source's bound too).
MAX_ABS_STAMP_S: Final = 1e9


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
    position: str = field(default="", compare=False)  # where it is in its file (for an error), if read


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


@dataclass
class TrialRecord:
    """One trial's samples and what is known of it: what a session is written from, and what the
    importers and generators make."""

    samples: list[TrackerSample]
    from_point: int | None = None
    to_point: int | None = None
    participant: str | None = None
    source: str | None = None
