"""A short replay for the ROS 2 tests: a bundled session's first frames through the in-process
chain (the services' cores, ``services/evaluation/inprocess.py``), each message as its service
would publish it (every field, its publisher's seq, wall times), and a recording of them."""

from __future__ import annotations

import functools
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

from rosbags.interfaces.typing import Typesdict
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from schemas import keys
from schemas.messages import (
    Derived,
    HandPrediction,
    Message,
    RobotState,
    TrackerFrame,
    TrialInfo,
    TrialMetrics,
    TrialSummary,
)
from schemas.ros2 import topics
from schemas.ros2.typestore import MSG_DIR
from schemas.scene import load_scene
from services.dataio.mcap_files import McapRecording
from services.dataio.sessions import bundled_sessions
from services.evaluation.chain import ServiceArgs
from services.evaluation.inprocess import session_messages
from services.executor.library import DEFAULT_CACHE, cache_key
from services.executor.settings import ExecutorSettings

T0 = 1_760_000_000.0  # the replay's wall clock at session time 0, s (2025-10-09)
HOP_S = 0.002  # each stage publishes this long after its input
_TOPIC = {stream.model: stream for stream in keys.STREAMS}
ROS_TYPES = {  # the ROS type on each topic, by its name after /hapticflow/<cell>/
    topics.JOINT_STATES: "sensor_msgs/msg/JointState",
    topics.PROP_POSE: "geometry_msgs/msg/PoseStamped",
    topics.SEGMENTS: "trajectory_msgs/msg/JointTrajectory",
    topics.MARKERS: "visualization_msgs/msg/MarkerArray",
    **{s.suffix: f"hapticflow_msgs/msg/{s.model.__name__}" for s in keys.STREAMS},
}


@dataclass(frozen=True)
class Published:
    message: Message
    key: str
    pub_wall: float  # the attachment's publication time


def library_file() -> Path:
    """The executor's trajectory library for its default settings (what ``make test`` builds)."""
    return DEFAULT_CACHE / f"trajectories-{cache_key(load_scene(), ExecutorSettings().limits())}.npz"


def _walls(message: Message) -> tuple[float, float, float]:
    frame = T0 + message.stamp
    return frame, frame + HOP_S / 2, frame + HOP_S


@functools.cache
def pipeline_messages(frames: int = 420, cell: str = "cell0") -> tuple[Published, ...]:
    """The first ``frames`` frames of the first bundled synthetic session and everything the services
    publish for them, in order, plus a trial summary (as the recorder would at the trial's end)."""
    session = bundled_sessions("synthetic/*.mcap")[0]
    seqs: Counter[str] = Counter()
    out: list[Published] = []
    seen = offset = 0  # frames so far; frames before this trial (each trial's replay counts from 0)
    for made in session_messages(session, ServiceArgs(), cell):
        if isinstance(made, TrialInfo) and made.phase == "start":
            offset = seen
        if isinstance(made, TrackerFrame):
            seen += 1
            if seen > frames:
                break
        data = made.model_dump()
        stream = _TOPIC[type(made)]
        data["frame_seq"] = made.frame_seq + offset  # one bridge's frames: one line of seq
        if isinstance(made, TrackerFrame):
            data["seq"] = made.seq + offset
        elif isinstance(made, TrialInfo):
            data["seq"] = seqs[stream.suffix]
            seqs[stream.suffix] += 1
        if isinstance(made, Derived):
            frame_wall, recv_wall, pub_wall = _walls(made)
            data |= {"seq": seqs[stream.suffix], "frame_wall": frame_wall, "recv_wall": recv_wall,
                     "pub_wall": pub_wall}  # fmt: skip
            seqs[stream.suffix] += 1
        else:
            pub_wall = T0 + made.stamp
        if isinstance(made, HandPrediction):  # the in-process chain leaves out what the service adds
            data |= {"model": "cgp", "window_s": 2.0, "horizon_s": 0.3, "fit_ms": 1.5,
                     "hyperparameters": {"length_x": 0.4, "sigma_x": 0.1}}  # fmt: skip
        message = type(made).model_validate(data)
        out.append(Published(message, stream.key(cell), pub_wall))
    last = out[-1].message
    metrics = TrialMetrics(
        strategy="STD", final_point=11, final_from="metadata", Td=1.2, Tr=2.5, Dr=0.8, SPd=1, SPr=0,
        Dh=0.4, timeline=[], segments=[], min_clearance_m=0.3, fallbacks={}, wait_s=-0.2,
    )  # fmt: skip
    summary = TrialSummary(
        cell=cell, seq=0, stamp=last.stamp, frame_seq=last.frame_seq, session="synthetic-p01", trial=0,
        from_point=2, to_point=11, frames=frames, frames_announced=frames, streams={}, rejected={},
        duration_s=last.stamp, metrics=metrics,
    )  # fmt: skip
    out.append(Published(summary, keys.RECORDER_TRIAL.key(cell), T0 + last.stamp + 0.01))
    return tuple(out)


RAW_PAYLOAD = b"\xc1 not msgpack"


def write_recording(path: Path, published: tuple[Published, ...]) -> Path:
    """A recording of ``published`` as the recorder writes one (log time 1 ms after publication),
    with one payload kept raw after the first robot state."""
    recording = McapRecording(path)
    raw_done = False
    for p in published:
        pub_ns = round(p.pub_wall * 1e9)
        recording.write(p.key, p.message, pub_ns + 1_000_000, pub_ns)
        if isinstance(p.message, RobotState) and not raw_done:
            recording.write_raw(keys.TRACKER_FRAME.key(p.message.cell), RAW_PAYLOAD, pub_ns + 2_000_000)
            raw_done = True
    recording.close()
    return path


def counts(published: tuple[Published, ...]) -> Counter[type[Message]]:
    return Counter(type(p.message) for p in published)


def trial_infos(published: tuple[Published, ...]) -> list[TrialInfo]:
    return [p.message for p in published if isinstance(p.message, TrialInfo)]


def reference_typestore() -> Typestore:
    """rosbags' Humble store and the package's .msg files, registered by rosbags alone."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    types: Typesdict = {}
    for path in sorted(MSG_DIR.glob("*.msg")):
        types.update(get_types_from_msg(path.read_text(), f"hapticflow_msgs/msg/{path.stem}"))
    store.register(types)
    return store
