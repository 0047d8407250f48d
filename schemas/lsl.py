"""The Lab Streaming Layer contract: which channels carry what, and the trial markers.

A tracker stream on LSL is numeric (``float32`` or ``double64``) and names its channels in its own
metadata (``<desc><channels><channel><label>``, the XDF convention LabRecorder keeps). hapticflow
reads a field from the channels labelled as below, in any order, from one stream or several (a
Unity scene publishing the hand and the head, an eye-tracker relay publishing the gaze ray). A
stream whose labels are not these can be mapped with ``channels=`` in its selector
(``services/tracker_bridge/lsl.py``). Units and frames are those of ``TrackerFrame``: metres in the
robot base frame, unit quaternions ``x, y, z, w``, the gaze a direction in the base frame. A NaN
channel is an absent value (an eye tracker that lost the pupil): the field is missing from that
sample, the rest of it is kept.

Trial markers are a string stream of type ``Markers`` (irregular rate, one channel), each sample
one ``TrialMarker`` as JSON, stamped with the time of the trial's first (``start``) or last
(``end``) sample on the tracker streams' clock.
"""

from __future__ import annotations

import json
from enum import StrEnum
from typing import Final, Literal

from pydantic import BaseModel, ConfigDict, ValidationError

from schemas.codec import DecodeError, Rejection, clip
from schemas.messages import Id, NonNegInt, Text


class TrackerField(StrEnum):
    """A ``TrackerFrame`` field a tracker stream may carry."""

    HAND = "hand"
    HAND_VELOCITY = "hand_velocity"
    HEAD_POSITION = "head_position"
    HEAD_ORIENTATION = "head_orientation"
    GAZE_DIRECTION = "gaze_direction"


# The channel labels of each field, in the order of the field's components.
LABELS: Final[dict[TrackerField, tuple[str, ...]]] = {
    TrackerField.HAND: ("hand_x", "hand_y", "hand_z"),
    TrackerField.HAND_VELOCITY: ("hand_vx", "hand_vy", "hand_vz"),
    TrackerField.HEAD_POSITION: ("head_x", "head_y", "head_z"),
    TrackerField.HEAD_ORIENTATION: ("head_qx", "head_qy", "head_qz", "head_qw"),
    TrackerField.GAZE_DIRECTION: ("gaze_x", "gaze_y", "gaze_z"),
}
# The stream types lsl-replay gives its streams: XDF's content types (MoCap for poses, Gaze for
# an eye tracker's ray, Markers for events; github.com/sccn/xdf/wiki/Meta-Data).
MOCAP_TYPE: Final = "MoCap"
GAZE_TYPE: Final = "Gaze"
MARKERS_TYPE: Final = "Markers"
MAX_MARKER_CHARS: Final = 1024  # a marker is a few fields; more is not one
# The stream names ``hapticflow lsl-replay`` plays a session out on and the bridge reads by
# default: ``<prefix>-tracker`` (every field in one stream) or, split as a lab's devices publish
# them, ``<prefix>-hand``, ``<prefix>-head`` and ``<prefix>-gaze``; and ``<prefix>-trials``.
DEFAULT_PREFIX: Final = "hapticflow"


def stream_name(prefix: str, role: str) -> str:
    return f"{prefix}-{role}"


class TrialMarker(BaseModel):
    """A trial's start or end, as a lab's scene sends it on its marker stream."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    phase: Literal["start", "end"]
    trial: NonNegInt
    from_point: int | None = None
    to_point: int | None = None
    participant: Id | None = None
    source: Text | None = None


def marker_text(marker: TrialMarker) -> str:
    return marker.model_dump_json(exclude_none=True)


def parse_marker(text: str) -> TrialMarker:
    """A marker sample's text as a ``TrialMarker``; a ``DecodeError`` naming what is wrong."""
    if len(text) > MAX_MARKER_CHARS:
        raise DecodeError(
            Rejection.TOO_LARGE, f"a marker of {len(text)} characters, at most {MAX_MARKER_CHARS}"
        )
    try:
        obj = json.loads(text)
    except ValueError:
        raise DecodeError(Rejection.UNDECODABLE, f"marker not JSON: {clip(text, 48)!r}") from None
    if not isinstance(obj, dict):
        raise DecodeError(Rejection.NOT_A_MAP, f"marker is JSON {type(obj).__name__}, expected an object")
    try:
        return TrialMarker.model_validate(obj)
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first["loc"]) or "marker"
        raise DecodeError(
            Rejection.SCHEMA, clip(f"marker {where}: {first['msg']} (got {first.get('input')!r})", 200)
        ) from None
