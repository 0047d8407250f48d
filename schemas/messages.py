"""The message contract of hapticflow: every payload on ``hri/**`` is one of these models.

Positions are metres in the robot base frame, z up; times are seconds. ``stamp`` is session time
(the source tracker frame's time), wall-clock fields are ``time.time()`` on the machine that wrote
them. A tracker frame's own publication time travels in the Zenoh attachment (see
``schemas.codec.Attachment``) so that a replayed frame is byte-identical to the recorded one.
"""

from __future__ import annotations

from typing import Annotated, ClassVar, Literal

from pydantic import BaseModel, ConfigDict, Field

from schemas.codec import DEFAULT_MAX_BYTES, DEFAULT_MAX_MAP_LEN, LARGE_MAX_BYTES, LARGE_MAX_MAP_LEN

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]  # x, y, z, w
NonNegInt = Annotated[int, Field(ge=0)]
PointKind = Literal["interaction", "safe"]


class Message(BaseModel):
    """Base of every stream message: the header DESIGN.md requires."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
    SCHEMA: ClassVar[str] = "Message"
    VERSION: ClassVar[int] = 1
    # larger payloads are refused before they are read (codec ``too_large``)
    MAX_BYTES: ClassVar[int] = DEFAULT_MAX_BYTES
    MAX_MAP_LEN: ClassVar[int] = DEFAULT_MAX_MAP_LEN

    cell: Annotated[str, Field(min_length=1, pattern=r"^[A-Za-z0-9_\-]+$")]
    seq: NonNegInt = Field(description="Per publisher, strictly increasing.")
    stamp: float = Field(description="Session time of the source tracker frame, s.")
    frame_seq: NonNegInt = Field(description="seq of the source tracker frame (lineage).")

    @classmethod
    def schema_id(cls) -> str:
        return f"{cls.SCHEMA}/{cls.VERSION}"


class Derived(Message):
    """A message computed from a tracker frame: carries the wall times for per-hop latency."""

    frame_wall: float = Field(description="Wall time the source tracker frame was published, s.")
    recv_wall: float = Field(description="Wall time this stage received the input it answers, s.")
    pub_wall: float = Field(description="Wall time this message was published, s.")


class TrackerFrame(Message):
    """One tracker sample: the clock of the pipeline (``frame_seq == seq``)."""

    SCHEMA: ClassVar[str] = "TrackerFrame"
    session: str = Field(description="Id of the recorded or live session.")
    trial: NonNegInt = Field(description="Index of the trial within the session.")
    hand: Vec3
    hand_velocity: Vec3 | None = None
    head_position: Vec3 | None = None
    head_orientation: Quat | None = None
    gaze_direction: Vec3 | None = Field(default=None, description="Unit vector, robot base frame.")


class TrialInfo(Message):
    """Announces the start or end of a trial on ``tracker/trial``."""

    SCHEMA: ClassVar[str] = "TrialInfo"
    phase: Literal["start", "end"]
    session: str
    trial: NonNegInt
    from_point: int | None = None
    to_point: int | None = None
    participant: str | None = None
    source: str | None = Field(default=None, description="Where the motion comes from.")
    frames: NonNegInt = Field(default=0, description="Frames published in the trial (on 'end').")


class HandPrediction(Derived):
    """The predicted hand at ``stamp + horizon_s`` (one per tracker frame)."""

    SCHEMA: ClassVar[str] = "HandPrediction"
    model: str
    valid: bool = Field(description="False while the window is too short to fit; mean = last hand.")
    mean: Vec3
    variance: Vec3
    window_s: float
    horizon_s: float
    fit_ms: float
    hyperparameters: dict[str, float] = Field(default_factory=dict)


class TargetDecision(Derived):
    """The point the robot should go to for one frame."""

    SCHEMA: ClassVar[str] = "TargetDecision"
    strategy: str
    point: int
    kind: PointKind
    rule: Literal["nn", "gp", "gaze", "safe"]
    hand_used: Vec3
    fallback: bool = False
    fallback_reason: str | None = None


class RobotState(Derived):
    """The robot after advancing to ``stamp`` (one per target)."""

    SCHEMA: ClassVar[str] = "RobotState"
    executor: str
    joints: tuple[float, ...] | None = None
    joint_velocities: tuple[float, ...] | None = None
    tcp_position: Vec3
    tcp_orientation: Quat | None = None
    prop_position: Vec3
    segment_from: int | None = None
    segment_to: int | None = None
    target: int | None = None
    moving: bool
    human_distance_m: float = Field(description="Prop to human-sphere surface, m.")
    mode: str | None = Field(default=None, description="The executor's mode (complete | preempt).")
    prop_path_m: float | None = Field(
        default=None, description="Path length of the prop since the robot started, m (summed at 125 Hz)."
    )


class ExecutorEvent(Derived):
    """Segment starts, arrivals, holds and stops."""

    SCHEMA: ClassVar[str] = "ExecutorEvent"
    event: Literal["segment_start", "arrived", "hold", "resume", "protective_stop"]
    point_from: int | None = None
    point_to: int | None = None
    detail: str = ""
    at_stamp: float | None = Field(
        default=None, description="Session time the event happened in the control loop, s."
    )
    via: tuple[int, ...] = Field(
        default=(), description="Safe points a starting segment passes through on its way (library route)."
    )


class StreamStats(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    messages: NonNegInt = 0
    first_seq: int | None = None
    last_seq: int | None = None
    seq_gaps: NonNegInt = Field(default=0, description="Messages missing, judged from seq.")


class Detection(BaseModel):
    """One change of the strategy's decided point (the detection timeline)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    t: float = Field(description="Time since the trial's start, s.")
    point: int
    kind: PointKind
    rule: str


class SegmentSpan(BaseModel):
    """One robot segment of the trial, with how it ended."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    start_t: float = Field(description="Time since the trial's start, s.")
    end_t: float | None = None
    from_point: int | None = Field(description="None: started between points (replanned).")
    to_point: int
    via: tuple[int, ...] = ()
    outcome: Literal["arrived", "preempted", "stopped", "held", "open"]


class HopLatency(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    n: NonNegInt
    p50_ms: float
    p99_ms: float
    max_ms: float


class TrialMetrics(BaseModel):
    """The paper's trial metrics (§V-B), times from the trial's start, and what led to them."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    strategy: str | None = None
    executor_mode: str | None = None
    final_point: int
    final_from: Literal["metadata", "nearest_to_last_hand"]
    Td: float | None = Field(description="The strategy settles on the final point, s (None: never).")
    Tr: float | None = Field(description="The robot arrives at the final point to stay, s (None: never).")
    Dr: float = Field(description="Path length of the prop from the start to Tr (or the end), m.")
    SPd: NonNegInt = Field(description="Safe points the strategy detected (distinct).")
    SPr: NonNegInt = Field(description="Safe points the robot passed through as via points (distinct).")
    Dh: float | None = Field(description="Mean prop to human-sphere distance, start to Tr (or the end), m.")
    timeline: list[Detection]
    segments: list[SegmentSpan]
    min_clearance_m: float | None = Field(description="Smallest prop to human-sphere distance, m.")
    fallbacks: dict[str, int] = Field(description="Decisions taken without the strategy's full input.")
    deadline_misses: NonNegInt = 0
    latency: dict[str, HopLatency] = Field(default_factory=dict)


class TrialSummary(Message):
    """What the recorder saw of one trial (``recorder/trial``)."""

    SCHEMA: ClassVar[str] = "TrialSummary"
    MAX_BYTES: ClassVar[int] = LARGE_MAX_BYTES  # a long live trial's timeline and segments
    MAX_MAP_LEN: ClassVar[int] = LARGE_MAX_MAP_LEN
    session: str
    trial: NonNegInt
    from_point: int | None = None
    to_point: int | None = None
    frames: NonNegInt
    frames_announced: NonNegInt
    streams: dict[str, StreamStats]
    rejected: dict[str, int] = Field(description="Payloads rejected, per reason.")
    duration_s: float
    recording: str | None = None
    metrics: TrialMetrics | None = Field(default=None, description="None: the trial had no decisions.")


# Replies of the per-service queryables (not streams, so no stream header).


class ServiceStatus(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    SCHEMA: ClassVar[str] = "ServiceStatus"
    VERSION: ClassVar[int] = 1
    MAX_BYTES: ClassVar[int] = LARGE_MAX_BYTES  # a reply for every cell a service serves
    MAX_MAP_LEN: ClassVar[int] = LARGE_MAX_MAP_LEN

    service: str
    cell: str
    uptime_s: float
    messages_in: dict[str, int]
    messages_out: dict[str, int]
    rejected: dict[str, int] = Field(description="Dropped inputs, per reason.")
    rejected_by_key: dict[str, dict[str, int]] = Field(default_factory=dict)
    last_rejection: str | None = None
    fallbacks: NonNegInt = 0
    deadline_misses: NonNegInt = 0
    extra: dict[str, float | int | str] = Field(default_factory=dict)

    @classmethod
    def schema_id(cls) -> str:
        return f"{cls.SCHEMA}/{cls.VERSION}"


class ServiceConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")
    SCHEMA: ClassVar[str] = "ServiceConfig"
    VERSION: ClassVar[int] = 1
    MAX_BYTES: ClassVar[int] = LARGE_MAX_BYTES  # a reply for every cell a service serves
    MAX_MAP_LEN: ClassVar[int] = LARGE_MAX_MAP_LEN

    service: str
    cell: str
    settings: dict[str, object]

    @classmethod
    def schema_id(cls) -> str:
        return f"{cls.SCHEMA}/{cls.VERSION}"


STREAM_MODELS: tuple[type[Message], ...] = (
    TrackerFrame,
    TrialInfo,
    HandPrediction,
    TargetDecision,
    RobotState,
    ExecutorEvent,
    TrialSummary,
)
REPLY_MODELS: tuple[type[BaseModel], ...] = (ServiceStatus, ServiceConfig)
