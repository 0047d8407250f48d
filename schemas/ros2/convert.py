"""hapticflow's messages as ROS 2 messages: what the ros2 adapter publishes and the rosbag2 export
writes, mapped here once (``RosMapping.convert``).

Topics, per cell (``topic``), under ``/hapticflow/<cell>/``:

- ``joint_states``, ``sensor_msgs/msg/JointState``: each ``RobotState`` with the UR5's six joints;
- ``prop_pose``, ``geometry_msgs/msg/PoseStamped``: each ``RobotState``'s prop centre, TCP orientation;
- ``segments``, ``trajectory_msgs/msg/JointTrajectory``: each ``segment_start`` whose path the
  trajectory library has (``paths``);
- ``markers``, ``visualization_msgs/msg/MarkerArray``: the hand (each frame), the prediction, the target;
- ``tracker/frame`` … ``recorder/trial``, ``hapticflow_msgs/msg/<Model>``: every message with all
  its fields (``custom``), on its stream's suffix (``hri/cell0/tracker/frame`` →
  ``/hapticflow/cell0/tracker/frame``).

Every topic is outside ``hri/**``, whose payloads are msgpack for everything of hapticflow that reads it.

Header stamps: the wall time the message was *published* (the Zenoh attachment's ``pub_wall``,
which the recorder keeps as the MCAP publish time), not its session ``stamp``: ROS tools (tf2,
RViz, rqt, ``ros2 bag``) take a header stamp as ROS time, the system clock, and a replay's session
time starts near 0 (1970). The session time is in every ``hapticflow_msgs`` message
(``lineage.session_stamp``). ``header.frame_id``: the scene's robot base frame (``base``: the UR
controller's base frame, the one the scene's points are in; the UR ROS 2 description's ``base_link``
is the same origin turned 180° about z, Universal_Robots_ROS2_Description ``doc/robot_frames.rst``).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Final

import numpy as np

from schemas import keys
from schemas.messages import (
    Derived,
    ExecutorEvent,
    HandPrediction,
    Message,
    Quat,
    RobotState,
    TargetDecision,
    TrackerFrame,
    TrialInfo,
    TrialSummary,
    Vec3,
)
from schemas.ros2.topics import JOINT_STATES, MARKERS, PROP_POSE, RAW, ROOT, SEGMENTS, topic
from schemas.ros2.typestore import PACKAGE, build, to_cdr
from schemas.scene import Scene

# The joint names of the UR ROS 2 driver's /joint_states, in the controller's joint order (base to
# wrist 3): Universal_Robots_ROS2_Description urdf/ur_macro.xacro with an empty tf_prefix. The
# joint angles are the controller's (ur_rtde's getActualQ), which the driver publishes unchanged.
UR_JOINT_NAMES: Final = (
    "shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint",
    "wrist_3_joint",
)  # fmt: skip
# what building or serializing raises for a value its ROS field cannot hold (an integer past the
# field's width: a point id beyond int64, a negative seq)
UNREPRESENTABLE: Final = (struct.error, OverflowError, ValueError)
NO_POINT: Final = -1  # hapticflow_msgs' NO_POINT: an optional point id that is absent
IDENTITY: Final[Quat] = (0.0, 0.0, 0.0, 1.0)
# Markers (visualization_msgs/msg/Marker): sizes, m; colours RGBA in [0, 1]
HAND_DIAMETER_M: Final = 0.06  # about a hand's breadth
TARGET_SIZE_M: Final = 0.08  # the prop block's edge (services/kinematics/ur5.py PROP_SIZE_M)
MIN_PREDICTION_M: Final = 0.02  # the prediction's 2-sigma ellipsoid, at least this wide per axis
HAND_COLOUR: Final = (0.2, 0.6, 1.0, 1.0)
PREDICTION_COLOUR: Final = (0.6, 0.3, 1.0, 0.5)
INTERACTION_COLOUR: Final = (0.1, 0.8, 0.2, 0.9)
SAFE_COLOUR: Final = (1.0, 0.6, 0.0, 0.9)
SPHERE: Final = 2  # visualization_msgs/msg/Marker SPHERE
CUBE: Final = 1  # visualization_msgs/msg/Marker CUBE
ADD: Final = 0  # visualization_msgs/msg/Marker ADD (a marker of the same ns and id is replaced)

CUSTOM_TYPES: Final[dict[type[Message], str]] = {
    model: f"{PACKAGE}/msg/{model.__name__}"
    for model in (TrackerFrame, TrialInfo, HandPrediction, TargetDecision, RobotState, ExecutorEvent,
                  TrialSummary)
}  # fmt: skip
_SUFFIX: Final[dict[type[Message], str]] = {stream.model: stream.suffix for stream in keys.STREAMS}

# a segment's path: sample times from its start (s), and the joints at each (rad, a row per time)
JointPath = tuple[np.ndarray, np.ndarray]
# (start point, end point, via) → the library's path of that segment, None if it has none
PathOf = Callable[[int, int, tuple[int, ...]], JointPath | None]


def ros_time(ns: int) -> Any:
    """builtin_interfaces/msg/Time of a wall time in ns since the epoch."""
    sec, nanosec = divmod(ns, 1_000_000_000)
    return build("builtin_interfaces/msg/Time", sec=sec, nanosec=nanosec)


def ros_duration(seconds: float) -> Any:
    ns = round(seconds * 1e9)
    sec, nanosec = divmod(ns, 1_000_000_000)
    return build("builtin_interfaces/msg/Duration", sec=sec, nanosec=nanosec)


def header(ns: int, frame_id: str) -> Any:
    return build("std_msgs/msg/Header", stamp=ros_time(ns), frame_id=frame_id)


def point(p: Vec3 | None) -> Any:
    x, y, z = p if p is not None else (0.0, 0.0, 0.0)
    return build("geometry_msgs/msg/Point", x=x, y=y, z=z)


def vector(v: Vec3 | None) -> Any:
    x, y, z = v if v is not None else (0.0, 0.0, 0.0)
    return build("geometry_msgs/msg/Vector3", x=x, y=y, z=z)


def quaternion(q: Quat | None) -> Any:
    x, y, z, w = q if q is not None else IDENTITY
    return build("geometry_msgs/msg/Quaternion", x=x, y=y, z=z, w=w)


def _point_id(value: int | None) -> int:
    return NO_POINT if value is None else value


def _nan(value: float | None) -> float:
    return math.nan if value is None else value


def lineage(message: Message) -> Any:
    return build(
        f"{PACKAGE}/msg/Lineage",
        cell=message.cell,
        seq=message.seq,
        session_stamp=message.stamp,
        frame_seq=message.frame_seq,
    )


def wall_times(message: Derived) -> Any:
    return build(
        f"{PACKAGE}/msg/WallTimes",
        frame_wall=message.frame_wall,
        recv_wall=message.recv_wall,
        pub_wall=message.pub_wall,
    )


@dataclass(frozen=True)
class RosMessage:
    """One ROS message to publish or write: its topic, its type and the rosbags object."""

    topic: str
    msgtype: str
    message: Any

    def cdr(self) -> bytes:
        return to_cdr(self.message, self.msgtype)


@dataclass(frozen=True)
class Converted:
    """What a hapticflow message became, and the standard messages it could not become (a reason
    each: ``no_joints``, ``no_library``, ``segment_between_points``, ``segment_not_in_library``,
    ``unknown_point``, ``prediction_not_valid``)."""

    messages: tuple[RosMessage, ...]
    skipped: tuple[str, ...] = ()


@dataclass(frozen=True)
class RosMapping:
    """How hapticflow's messages become ROS messages: the scene (the target's position, the base
    frame), the trajectory library's paths (``paths``: None, no segment trajectories), which
    topics (``standard``: the well-known types; ``custom``: every message as ``hapticflow_msgs``)."""

    scene: Scene
    paths: PathOf | None = None
    standard: bool = True
    custom: bool = True
    root: str = ROOT

    @property
    def frame_id(self) -> str:
        return self.scene.robot.frame

    def convert(self, message: Message, published_ns: int) -> Converted:
        """The ROS messages of ``message``, stamped ``published_ns`` (its publication wall time, ns)."""
        out: list[RosMessage] = []
        skipped: list[str] = []
        stamp = header(published_ns, self.frame_id)
        if self.standard:
            self._standard(message, stamp, out, skipped)
        if self.custom:
            out.append(
                RosMessage(
                    topic(message.cell, _SUFFIX[type(message)], self.root),
                    CUSTOM_TYPES[type(message)],
                    custom_message(message, stamp, self.scene),
                )
            )
        return Converted(tuple(out), tuple(skipped))

    def raw(self, key: str, payload: bytes, received_ns: int) -> RosMessage:
        """A payload that did not decode (a recording's raw channel), as it came."""
        data = np.frombuffer(payload, dtype=np.uint8)
        message = build(f"{PACKAGE}/msg/RawPayload", header=header(received_ns, ""), key=key, data=data)
        return RosMessage(f"/{self.root}/{RAW}", f"{PACKAGE}/msg/RawPayload", message)

    def _standard(self, message: Message, stamp: Any, out: list[RosMessage], skipped: list[str]) -> None:
        cell = message.cell
        if isinstance(message, RobotState):
            state = joint_state(message, stamp)
            if state is None:
                skipped.append("no_joints")
            else:
                out.append(
                    RosMessage(topic(cell, JOINT_STATES, self.root), "sensor_msgs/msg/JointState", state)
                )
            out.append(
                RosMessage(
                    topic(cell, PROP_POSE, self.root),
                    "geometry_msgs/msg/PoseStamped",
                    prop_pose(message, stamp),
                )
            )
        elif isinstance(message, ExecutorEvent) and message.event == "segment_start":
            found = self._path(message)
            if isinstance(found, str):
                skipped.append(found)
            else:
                trajectory = joint_trajectory(found, stamp)
                out.append(
                    RosMessage(
                        topic(cell, SEGMENTS, self.root), "trajectory_msgs/msg/JointTrajectory", trajectory
                    )
                )
        elif isinstance(message, TrackerFrame | HandPrediction | TargetDecision):
            marker = self._marker(message, stamp)
            if isinstance(marker, str):
                skipped.append(marker)
            else:
                markers = build("visualization_msgs/msg/MarkerArray", markers=[marker])
                out.append(
                    RosMessage(topic(cell, MARKERS, self.root), "visualization_msgs/msg/MarkerArray", markers)
                )

    def _path(self, event: ExecutorEvent) -> JointPath | str:
        if self.paths is None:
            return "no_library"
        if event.point_from is None or event.point_to is None:
            return "segment_between_points"  # planned online from where the arm stood: no library path
        found = self.paths(event.point_from, event.point_to, event.via)
        return "segment_not_in_library" if found is None else found

    def _marker(self, message: TrackerFrame | HandPrediction | TargetDecision, stamp: Any) -> Any:
        if isinstance(message, TrackerFrame):
            return marker(stamp, "hand", SPHERE, message.hand, (HAND_DIAMETER_M,) * 3, HAND_COLOUR)
        if isinstance(message, HandPrediction):
            if not message.valid:
                return "prediction_not_valid"
            # the 2-sigma ellipsoid: 4 standard deviations across per axis
            size = [max(MIN_PREDICTION_M, 4 * math.sqrt(max(v, 0.0))) for v in message.variance]
            return marker(stamp, "prediction", SPHERE, message.mean, size, PREDICTION_COLOUR)
        position = scene_position(self.scene, message.point)
        if position is None:
            return "unknown_point"
        safe = message.kind == "safe"
        colour = SAFE_COLOUR if safe else INTERACTION_COLOUR
        return marker(stamp, "target", CUBE if safe else SPHERE, position, (TARGET_SIZE_M,) * 3, colour)


def scene_position(scene: Scene, point_id: int) -> Vec3 | None:
    """A scene point's position (the selector's point ids: ``schemas.scene.Scene.point``), None if none."""
    return next((p.position for p in scene.points if p.id == point_id), None)


def joint_state(state: RobotState, stamp: Any) -> Any | None:
    """The UR5's joints (positions, velocities; no efforts), None without six joints."""
    if state.joints is None or len(state.joints) != len(UR_JOINT_NAMES):
        return None
    velocities = state.joint_velocities if state.joint_velocities is not None else ()
    if len(velocities) not in (0, len(UR_JOINT_NAMES)):
        velocities = ()  # JointState: empty, or one per name
    return build(
        "sensor_msgs/msg/JointState",
        header=stamp,
        name=list(UR_JOINT_NAMES),
        position=state.joints,
        velocity=velocities,
    )


def prop_pose(state: RobotState, stamp: Any) -> Any:
    """The prop's centre with the TCP's orientation (the prop is fixed to the flange unturned)."""
    pose = build(
        "geometry_msgs/msg/Pose",
        position=point(state.prop_position),
        orientation=quaternion(state.tcp_orientation),
    )
    return build("geometry_msgs/msg/PoseStamped", header=stamp, pose=pose)


def joint_trajectory(path: JointPath, stamp: Any) -> Any:
    """A segment's planned path: each library sample's joints and its time from the segment's start
    (stamp: the segment_start's publication, when it began)."""
    times, positions = path
    points = [
        build("trajectory_msgs/msg/JointTrajectoryPoint", positions=q, time_from_start=ros_duration(float(t)))
        for t, q in zip(times, positions, strict=True)
    ]
    return build(
        "trajectory_msgs/msg/JointTrajectory", header=stamp, joint_names=list(UR_JOINT_NAMES), points=points
    )


def marker(
    stamp: Any,
    ns: str,
    shape: int,
    position: Vec3,
    size: Sequence[float],
    colour: tuple[float, float, float, float],
) -> Any:
    """One marker (id 0 of its namespace: each new one replaces the last), no lifetime limit."""
    pose = build("geometry_msgs/msg/Pose", position=point(position), orientation=quaternion(None))
    r, g, b, a = colour
    return build(
        "visualization_msgs/msg/Marker",
        header=stamp,
        ns=ns,
        id=0,
        type=shape,
        action=ADD,
        pose=pose,
        scale=vector((size[0], size[1], size[2])),
        color=build("std_msgs/msg/ColorRGBA", r=r, g=g, b=b, a=a),
    )


def custom_message(message: Message, stamp: Any, scene: Scene) -> Any:
    """``message`` as its ``hapticflow_msgs`` type, every field."""
    common: dict[str, Any] = {"header": stamp, "lineage": lineage(message)}
    if isinstance(message, Derived):
        common["wall"] = wall_times(message)
    name = CUSTOM_TYPES[type(message)]
    if isinstance(message, TrackerFrame):
        return build(
            name, **common, session=message.session, trial=message.trial, hand=point(message.hand),
            has_hand_velocity=message.hand_velocity is not None, hand_velocity=vector(message.hand_velocity),
            has_head_position=message.head_position is not None, head_position=point(message.head_position),
            has_head_orientation=message.head_orientation is not None,
            head_orientation=quaternion(message.head_orientation),
            has_gaze_direction=message.gaze_direction is not None,
            gaze_direction=vector(message.gaze_direction),
        )  # fmt: skip
    if isinstance(message, TrialInfo):
        return build(
            name, **common, phase=message.phase, session=message.session, trial=message.trial,
            from_point=_point_id(message.from_point), to_point=_point_id(message.to_point),
            participant=message.participant or "", source=message.source or "", frames=message.frames,
        )  # fmt: skip
    if isinstance(message, HandPrediction):
        return _prediction(name, common, message)
    if isinstance(message, TargetDecision):
        position = scene_position(scene, message.point)
        return build(
            name, **common, strategy=message.strategy, point=message.point, kind=message.kind,
            rule=message.rule,
            has_position=position is not None, position=point(position), hand_used=point(message.hand_used),
            has_head_used=message.head_used is not None, head_used=point(message.head_used),
            fallback=message.fallback, fallback_reason=message.fallback_reason or "",
        )  # fmt: skip
    if isinstance(message, RobotState):
        return _state(name, common, message)
    if isinstance(message, ExecutorEvent):
        return build(
            name, **common, event=message.event, point_from=_point_id(message.point_from),
            point_to=_point_id(message.point_to), detail=message.detail, at_stamp=_nan(message.at_stamp),
            via=message.via,
        )  # fmt: skip
    assert isinstance(message, TrialSummary)
    return _summary(name, common, message)


def _prediction(name: str, common: dict[str, Any], message: HandPrediction) -> Any:
    goal = message.goal
    belief = (
        build(
            f"{PACKAGE}/msg/GoalBelief",
            points=goal.points,
            probabilities=goal.probabilities,
            not_reaching=goal.not_reaching,
            origin=_point_id(goal.origin),
        )
        if goal is not None
        else build(f"{PACKAGE}/msg/GoalBelief", origin=NO_POINT)
    )
    return build(
        name, **common, model=message.model, valid=message.valid, mean=point(message.mean),
        variance=vector(message.variance), window_s=message.window_s, horizon_s=message.horizon_s,
        fit_ms=message.fit_ms, hyperparameter_names=list(message.hyperparameters),
        hyperparameter_values=list(message.hyperparameters.values()), has_goal=goal is not None, goal=belief,
    )  # fmt: skip


def _state(name: str, common: dict[str, Any], message: RobotState) -> Any:
    joints = message.joints or ()
    return build(
        name, **common, executor=message.executor,
        joint_names=list(UR_JOINT_NAMES) if len(joints) == len(UR_JOINT_NAMES) else [],
        joints=joints, joint_velocities=message.joint_velocities or (),
        tcp_position=point(message.tcp_position), has_tcp_orientation=message.tcp_orientation is not None,
        tcp_orientation=quaternion(message.tcp_orientation), prop_position=point(message.prop_position),
        segment_from=_point_id(message.segment_from), segment_to=_point_id(message.segment_to),
        target=_point_id(message.target), moving=message.moving, human_distance_m=message.human_distance_m,
        mode=message.mode or "", prop_path_m=_nan(message.prop_path_m),
        speed_profile=message.speed_profile or "",
    )  # fmt: skip


def _summary(name: str, common: dict[str, Any], message: TrialSummary) -> Any:
    m = message.metrics
    return build(
        name, **common, session=message.session, trial=message.trial,
        from_point=_point_id(message.from_point), to_point=_point_id(message.to_point), frames=message.frames,
        frames_announced=message.frames_announced, duration_s=message.duration_s,
        recording=message.recording or "", has_metrics=m is not None,
        strategy=(m.strategy or "") if m else "", final_point=m.final_point if m else NO_POINT,
        td=_nan(m.Td if m else None), tr=_nan(m.Tr if m else None), dr=m.Dr if m else math.nan,
        spd=m.SPd if m else 0, spr=m.SPr if m else 0, dh=_nan(m.Dh if m else None),
        min_clearance_m=_nan(m.min_clearance_m if m else None), wait_s=_nan(m.wait_s if m else None),
        json=message.model_dump_json(),
    )  # fmt: skip
