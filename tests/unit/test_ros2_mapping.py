"""hapticflow's messages as ROS 2 messages (schemas/ros2) and the ros2 adapter's core: every payload
decodes with rosbags' own CDR deserializer (a typestore made here from rosbags and the .msg files,
not ours) and carries the values of the messages it came from."""

from __future__ import annotations

import math
import re
from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from schemas import keys
from schemas.messages import (
    ExecutorEvent,
    HandPrediction,
    Message,
    RobotState,
    TargetDecision,
    TrackerFrame,
    TrialInfo,
    TrialSummary,
)
from schemas.ros2 import convert, topics
from schemas.ros2.typestore import CDR_LE_HEADER, MSG_DIR, custom_type_names
from schemas.scene import load_scene
from services.dataio.errors import BadFile
from services.dataio.trajectories import load_segment_paths
from services.executor.library import Library
from services.kinematics import ur5
from services.ros2.core import Ros2Out, published_ns
from tests.ros2_replay import ROS_TYPES, T0, Published, library_file, pipeline_messages, reference_typestore

pytestmark = pytest.mark.unit

SCENE = load_scene()
STANDARD = (
    "sensor_msgs/msg/JointState", "geometry_msgs/msg/PoseStamped", "trajectory_msgs/msg/JointTrajectory",
    "visualization_msgs/msg/MarkerArray",
)  # fmt: skip


def stamp_ns(header: Any) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def adapter_output(published: tuple[Published, ...], core: Ros2Out) -> dict[str, list[tuple[Message, bytes]]]:
    """Each topic's payloads, with the message each came from."""
    out: dict[str, list[tuple[Message, bytes]]] = defaultdict(list)
    for p in published:
        for ros in core.messages(p.message, published_ns(p.pub_wall, p.pub_wall + 0.001)):
            assert not ros.key.startswith("hri/") and ros.key == f"hapticflow/cell0/{ros.name}"
            out[ros.name].append((p.message, ros.cdr))
    return out


def test_every_payload_decodes_with_rosbags_and_carries_the_messages_values() -> None:
    published = pipeline_messages()
    paths = load_segment_paths(library_file())
    core = Ros2Out(convert.RosMapping(SCENE, paths.joint_path))
    out = adapter_output(published, core)
    store = reference_typestore()
    decoded: dict[str, list[tuple[Message, Any]]] = {
        name: [(m, store.deserialize_cdr(cdr, ROS_TYPES[name])) for m, cdr in items]
        for name, items in out.items()
    }
    assert all(cdr[:4] == CDR_LE_HEADER for items in out.values() for _, cdr in items)
    n = Counter(type(p.message) for p in published)
    states = [p.message for p in published if isinstance(p.message, RobotState)]
    events = [p.message for p in published if isinstance(p.message, ExecutorEvent)]
    starts = [e for e in events if e.event == "segment_start"]
    invalid = sum(isinstance(p.message, HandPrediction) and not p.message.valid for p in published)
    assert len(starts) >= 2 and 0 < invalid < n[HandPrediction] and len(states) == n[RobotState] > 400
    assert {name: len(items) for name, items in out.items()} == {
        topics.JOINT_STATES: n[RobotState],
        topics.PROP_POSE: n[RobotState],
        topics.SEGMENTS: len(starts),
        topics.MARKERS: n[TrackerFrame] + n[HandPrediction] - invalid + n[TargetDecision],
        **{s.suffix: n[s.model] for s in keys.STREAMS},
    }
    assert core.skipped == {"prediction_not_valid": invalid}
    wall_ns = {id(p.message): round(p.pub_wall * 1e9) for p in published}  # each one's publication
    for state, js in decoded[topics.JOINT_STATES]:
        assert isinstance(state, RobotState) and state.joints is not None
        assert js.name == list(convert.UR_JOINT_NAMES) and js.position.tolist() == list(state.joints)
        assert js.velocity.tolist() == list(state.joint_velocities or ()) and len(js.effort) == 0
        assert js.header.frame_id == "base" and stamp_ns(js.header) == wall_ns[id(state)]
        assert stamp_ns(js.header) > T0 * 1e9  # wall time, not the session's
    for state, pose in decoded[topics.PROP_POSE]:
        assert isinstance(state, RobotState) and state.tcp_orientation is not None
        assert stamp_ns(pose.header) == wall_ns[id(state)] and pose.header.frame_id == "base"
        p, q = pose.pose.position, pose.pose.orientation
        assert (p.x, p.y, p.z) == state.prop_position and (q.x, q.y, q.z, q.w) == state.tcp_orientation
    for event, trajectory in decoded[topics.SEGMENTS]:
        assert (
            isinstance(event, ExecutorEvent) and event.point_from is not None and event.point_to is not None
        )
        segment = paths.segments[(event.point_from, event.point_to)]
        assert trajectory.joint_names == list(convert.UR_JOINT_NAMES) and len(trajectory.points) == len(
            segment.t
        )
        assert np.array_equal(np.array([pt.positions for pt in trajectory.points]), segment.q)
        times = [pt.time_from_start.sec + pt.time_from_start.nanosec * 1e-9 for pt in trajectory.points]
        assert np.allclose(times, segment.t, atol=1e-9, rtol=0)
    for message, array in decoded[topics.MARKERS]:
        (mark,) = array.markers
        at = (mark.pose.position.x, mark.pose.position.y, mark.pose.position.z)
        if isinstance(message, TrackerFrame):
            assert (mark.ns, mark.type, at) == ("hand", convert.SPHERE, message.hand)
        elif isinstance(message, HandPrediction):
            assert (mark.ns, at) == ("prediction", message.mean)
            assert mark.scale.x == pytest.approx(max(0.02, 4 * math.sqrt(message.variance[0])))
        else:
            assert isinstance(message, TargetDecision)
            shape = convert.CUBE if message.kind == "safe" else convert.SPHERE
            assert (mark.ns, mark.type, at) == ("target", shape, SCENE.point(message.point).position)
    for frame, msg in decoded[keys.TRACKER_FRAME.suffix]:
        assert isinstance(frame, TrackerFrame)
        assert (msg.hand.x, msg.hand.y, msg.hand.z) == frame.hand and msg.session == frame.session
        assert (msg.lineage.seq, msg.lineage.session_stamp, msg.lineage.cell) == (
            frame.seq,
            frame.stamp,
            "cell0",
        )
        assert msg.has_gaze_direction is (frame.gaze_direction is not None)
    for state, msg in decoded[keys.EXECUTOR_STATE.suffix]:
        assert isinstance(state, RobotState)
        assert msg.joints.tolist() == list(state.joints or ()) and msg.wall.pub_wall == state.pub_wall
        assert (msg.segment_from, msg.segment_to, msg.target) == tuple(
            convert.NO_POINT if v is None else v for v in (state.segment_from, state.segment_to, state.target)
        )
    for decision, msg in decoded[keys.SELECTOR_TARGET.suffix]:
        assert isinstance(decision, TargetDecision)
        assert (msg.point, msg.kind, msg.rule, msg.strategy) == (
            decision.point, decision.kind, decision.rule, decision.strategy,
        )  # fmt: skip
        assert (msg.position.x, msg.position.y, msg.position.z) == SCENE.point(decision.point).position
    for prediction, msg in decoded[keys.PREDICTOR_HAND.suffix]:
        assert isinstance(prediction, HandPrediction)
        assert dict(zip(msg.hyperparameter_names, msg.hyperparameter_values.tolist(), strict=True)) == (
            prediction.hyperparameters
        )
    (summary, msg), = decoded[keys.RECORDER_TRIAL.suffix]  # fmt: skip
    assert isinstance(summary, TrialSummary) and summary.metrics is not None
    assert (msg.td, msg.tr, msg.dh, msg.wait_s, msg.final_point) == (1.2, 2.5, 0.4, -0.2, 11)
    assert TrialSummary.model_validate_json(msg.json) == summary
    infos = [m for m, _ in decoded[keys.TRACKER_TRIAL.suffix]]
    assert [msg.phase for _, msg in decoded[keys.TRACKER_TRIAL.suffix]] == [
        i.phase for i in infos if isinstance(i, TrialInfo)
    ]


def state(**changes: object) -> RobotState:
    base = RobotState(
        cell="cell-a", seq=0, stamp=1.0, frame_seq=3, frame_wall=1.0, recv_wall=1.0, pub_wall=1.0,
        executor="kinematic", tcp_position=(0.1, 0.2, 0.3), prop_position=(0.1, 0.2, 0.3), moving=False,
        human_distance_m=0.4,
    )  # fmt: skip
    return base.model_copy(update=changes)


def event(**changes: object) -> ExecutorEvent:
    base = ExecutorEvent(
        cell="cell-a", seq=0, stamp=1.0, frame_seq=3, frame_wall=1.0, recv_wall=1.0, pub_wall=1.0,
        event="segment_start", point_from=2, point_to=11,
    )  # fmt: skip
    return base.model_copy(update=changes)


def test_a_message_with_no_ros_form_is_counted_not_raised() -> None:
    paths = load_segment_paths(library_file())
    core = Ros2Out(convert.RosMapping(SCENE, paths.joint_path, custom=False))
    names = [o.name for o in core.messages(state(), 5)]  # the stand-in: no joints
    assert names == [topics.PROP_POSE] and core.skipped == {"no_joints": 1}
    (joints, _pose) = core.messages(state(joints=(0.0,) * 6), 5)
    assert joints.key == "hapticflow/cell_a/joint_states"
    assert core.messages(event(point_from=None), 5) == []  # planned online, between points
    assert core.messages(event(via=(24,)), 5) == []  # not the route this library has
    assert core.messages(event(point_to=999), 5) == []
    decision = TargetDecision(
        cell="cell-a", seq=0, stamp=1.0, frame_seq=3, frame_wall=1.0, recv_wall=1.0, pub_wall=1.0,
        strategy="STA", point=999, kind="interaction", rule="nn", hand_used=(0.0, 0.0, 0.0),
    )  # fmt: skip
    assert core.messages(decision, 5) == []
    assert core.skipped == {
        "no_joints": 1, "segment_between_points": 1, "segment_not_in_library": 2, "unknown_point": 1,
    }  # fmt: skip
    unbounded = Ros2Out(convert.RosMapping(SCENE, None))  # no library; every message as hapticflow_msgs too
    assert [o.name for o in unbounded.messages(event(), 5)] == [keys.EXECUTOR_EVENT.suffix]
    assert unbounded.messages(event(via=(2**63,)), 5) == []  # past int64: no ROS field holds it
    info = TrialInfo(
        cell="c0", seq=0, stamp=0.0, frame_seq=0, phase="start", session="s", trial=0, from_point=2**63
    )
    assert unbounded.messages(info, 5) == []
    assert unbounded.skipped == {"no_library": 1, "unrepresentable": 2}


@pytest.mark.parametrize(
    ("pub_wall", "skipped"), [(1e300, 1), (-1e300, 1), (math.inf, 1), (math.nan, 1), (1e12, 2)]
)
def test_a_publication_time_no_stamp_holds_is_counted_unrepresentable(pub_wall: float, skipped: int) -> None:
    """An attachment's wall time past a float's range in ns (1e300 s: ``round`` overflows) or not a
    number is counted once, as any value no ROS field holds is, not raised (it was the handler's
    error); one past builtin_interfaces' int32 seconds (1e12 s), once per ROS message (joint_states,
    prop_pose) as before. The next message goes out."""
    core = Ros2Out(convert.RosMapping(SCENE, None, custom=False))
    assert core.received(state(joints=(0.0,) * 6), pub_wall, 2.0) == []
    assert core.skipped == {"unrepresentable": skipped}
    (joints, _pose) = core.received(state(joints=(0.0,) * 6), None, 2.0)  # none: when it came
    decoded: Any = reference_typestore().deserialize_cdr(joints.cdr, ROS_TYPES[joints.name])
    assert stamp_ns(decoded.header) == 2 * 10**9


def test_the_standard_types_have_the_same_fields_in_humble_and_jazzy() -> None:
    """So a Jazzy subscriber reads the Humble CDR: the wire is the same, field for field."""
    humble, jazzy = get_typestore(Stores.ROS2_HUMBLE), get_typestore(Stores.ROS2_JAZZY)
    seen: set[str] = set()
    todo = list(STANDARD)
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        assert humble.fielddefs[name][1] == jazzy.fielddefs[name][1], name
        todo += [str(n) for _, (kind, n) in humble.fielddefs[name][1] if kind == 2]
        todo += [str(n[0][1]) for _, (kind, n) in humble.fielddefs[name][1] if kind == 4 and n[0][0] == 2]
    assert "visualization_msgs/msg/Marker" in seen and "std_msgs/msg/Header" in seen


def test_the_constants_agree_with_the_kinematics_they_name() -> None:
    assert convert.UR_JOINT_NAMES == tuple(f"{j}_joint" for j in ur5.JOINTS)
    assert convert.TARGET_SIZE_M == ur5.PROP_SIZE_M and SCENE.robot.frame == "base"


# a field (lower case) or a constant (upper case, = its value), then "# " and what it is
FIELD = re.compile(r"^[A-Za-z0-9_/]+(\[<?=?\d*\])? ([a-z][a-z0-9_]*|[A-Z][A-Z0-9_]*=\S+)\s+# \S")


def test_every_field_of_every_hapticflow_msg_is_documented() -> None:
    names = custom_type_names()
    assert {n.rsplit("/", 1)[1] for n in names} >= {m.__name__ for m in convert.CUSTOM_TYPES}
    for path in sorted(MSG_DIR.glob("*.msg")):
        lines = path.read_text().splitlines()
        assert lines[0].startswith("# "), f"{path.name}: no description"
        for line in lines:
            if line.strip() and not line.startswith("#"):
                assert FIELD.match(line), f"{path.name}: {line!r} (a field, then '# ' and what it is)"
    assert (MSG_DIR.parent / "package.xml").read_text().count("<name>hapticflow_msgs</name>") == 1


def test_the_shared_library_reader_reads_what_the_executor_wrote(library: Library, tmp_path: Path) -> None:
    paths = load_segment_paths(library_file())
    assert set(paths.segments) == set(library.segments)
    for pair, segment in library.segments.items():
        mine = paths.segments[pair]
        assert (
            np.array_equal(mine.t, segment.t)
            and np.array_equal(mine.q, segment.q)
            and mine.via == segment.via
        )
    assert (
        paths.get(2, 11, (24,)) is None and paths.joint_path(2, 11, paths.segments[(2, 11)].via) is not None
    )
    cut = tmp_path / "cut.npz"
    cut.write_bytes(library_file().read_bytes()[:5000])
    for bad in (cut, tmp_path / "missing.npz", MSG_DIR / "Lineage.msg"):
        with pytest.raises(BadFile):
            load_segment_paths(bad)


def test_topic_names_are_ros_names_outside_hri() -> None:
    assert topics.topic("cell0", "joint_states") == "/hapticflow/cell0/joint_states"
    assert topics.cell_token("cell-a") == "cell_a" and topics.cell_token("7") == "cell_7"
    assert topics.key_of("/hapticflow/cell0/markers") == "hapticflow/cell0/markers"
    assert keys.parse_key(topics.key_of(topics.topic("cell0", "executor/state"))).model is None
