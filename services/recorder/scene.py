"""The cell as a 3D scene, in Foxglove's well-known types (``foxglove-sdk``), written beside the data
so a recording opened in Foxglove's 3D panel shows it: per cell, on ``scene/<cell>/…``,

- ``static``: the interaction points (blue), the safe points (green), the partition plane and the
  human sphere (once, when the cell's first message comes);
- ``hand``: the hand and its trail (the last second), from each tracker frame;
- ``prediction``: the predicted hand and its 2σ ellipsoid, from each valid prediction;
- ``target``: the point the selector decided (green for a safe point, orange for an interaction one);
- ``tf``: frame transforms ``world → base → link1 … link6`` from each robot state's joints (the UR5's
  DH chain) and ``world → prop`` (the prop's pose).

Pure: plain messages in, ``(topic, Foxglove message)`` out; times are the recording's log times.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from foxglove.messages import (
    Color,
    CubePrimitive,
    FrameTransform,
    FrameTransforms,
    LinePrimitive,
    LinePrimitiveLineType,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    SpherePrimitive,
    Timestamp,
    Vector3,
)
from scipy.spatial.transform import Rotation

from schemas.messages import HandPrediction, Message, RobotState, TargetDecision, TrackerFrame
from schemas.scene import Scene
from schemas.timing import FRAME_RATE_HZ
from services.kinematics import ur5

WORLD = "world"
TRAIL = int(FRAME_RATE_HZ)  # the hand's last second
POINT_M = 0.03
HAND_M = 0.04
IDENTITY = Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
Scene3D = SceneUpdate | FrameTransforms


def _color(r: float, g: float, b: float, a: float = 1.0) -> Color:
    return Color(r=r, g=g, b=b, a=a)


def _vec(v: Sequence[float] | np.ndarray) -> Vector3:
    return Vector3(x=float(v[0]), y=float(v[1]), z=float(v[2]))


def _quat(q: Sequence[float]) -> Quaternion:
    return Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))


def _pose(position: Sequence[float], orientation: Quaternion = IDENTITY) -> Pose:
    return Pose(position=_vec(position), orientation=orientation)


def _time(ns: int) -> Timestamp:
    return Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)


def _sphere(position: Sequence[float], size: Sequence[float], color: Color) -> SpherePrimitive:
    return SpherePrimitive(pose=_pose(position), size=_vec(size), color=color)


def _entity(entity_id: str, ns: int, **primitives: object) -> SceneEntity:
    return SceneEntity(timestamp=_time(ns), frame_id=WORLD, id=entity_id, **primitives)  # type: ignore[arg-type]


def _transform(ns: int, parent: str, child: str, matrix: np.ndarray) -> FrameTransform:
    rotation = Rotation.from_matrix(matrix[:3, :3]).as_quat()  # x, y, z, w
    return FrameTransform(
        timestamp=_time(ns), parent_frame_id=parent, child_frame_id=child,
        translation=_vec(matrix[:3, 3]), rotation=_quat(rotation),
    )  # fmt: skip


def static_scene(scene: Scene, ns: int) -> SceneUpdate:
    """The points, the partition plane and the human: what does not move."""
    points = [
        _sphere(
            p.position, (POINT_M,) * 3, _color(0.1, 0.8, 0.2) if p.kind == "safe" else _color(0.2, 0.4, 1.0)
        )
        for p in scene.points
    ]
    n = np.asarray(scene.partition.normal, dtype=float)
    n = n / np.linalg.norm(n)
    centre = np.mean([p.position for p in scene.points if p.kind == "safe"], axis=0)
    centre = centre - (float(n @ centre) - scene.partition.offset) * n  # onto the plane
    # a thin slab: its z axis turned onto the plane's normal
    turn = Rotation.align_vectors([n], [[0.0, 0.0, 1.0]])[0].as_quat()
    plane = CubePrimitive(pose=_pose(centre, _quat(turn)), size=Vector3(x=1.2, y=1.2, z=0.002),
                          color=_color(1.0, 1.0, 1.0, 0.15))  # fmt: skip
    human = _sphere(scene.human.centre, (2 * scene.human.radius,) * 3, _color(1.0, 0.2, 0.2, 0.3))
    return SceneUpdate(entities=[
        _entity("points", ns, spheres=points),
        _entity("partition_plane", ns, cubes=[plane]),
        _entity("human", ns, spheres=[human]),
    ])  # fmt: skip


def link_transforms(base: np.ndarray, joints: Sequence[float], ns: int) -> list[FrameTransform]:
    """``world → base → link1 … link6`` for ``joints`` (link k is DH frame k, link6 the flange)."""
    out = [_transform(ns, WORLD, "base", base)]
    parent = "base"
    for k in range(6):
        child = f"link{k + 1}"
        out.append(
            _transform(ns, parent, child, ur5.dh_row(float(joints[k]), ur5.D[k], ur5.A[k], ur5.ALPHA[k]))
        )
        parent = child
    return out


@dataclass
class _Cell:
    trail: deque[tuple[float, float, float]] = field(default_factory=lambda: deque(maxlen=TRAIL))


class SceneWriter:
    """Turns each recorded message into the scene messages that show it (per cell)."""

    def __init__(self, scene: Scene) -> None:
        self.scene = scene
        self._cells: dict[str, _Cell] = {}
        self._points = {p.id: p for p in scene.points}  # a decision's point, looked up per frame
        yaw = scene.robot.yaw_rad
        self._base = np.eye(4)
        self._base[:3, :3] = Rotation.from_euler("z", yaw).as_matrix()
        self._base[:3, 3] = scene.robot.position

    def forget(self, cell: str) -> None:
        self._cells.pop(cell, None)

    def messages(self, message: Message, ns: int) -> list[tuple[str, Scene3D]]:
        """The scene messages for ``message``, received at ``ns`` (log time, ns)."""
        prefix = f"scene/{message.cell}/"
        out: list[tuple[str, Scene3D]] = []
        state = self._cells.get(message.cell)
        if state is None:
            state = self._cells[message.cell] = _Cell()
            out.append((prefix + "static", static_scene(self.scene, ns)))
        if isinstance(message, TrackerFrame):
            state.trail.append(message.hand)
            out.append((prefix + "hand", self._hand(message, state, ns)))
        elif isinstance(message, HandPrediction) and message.valid:
            out.append((prefix + "prediction", self._prediction(message, ns)))
        elif isinstance(message, TargetDecision):
            point = self._points.get(message.point)
            if point is not None:
                color = _color(0.1, 0.9, 0.3) if point.kind == "safe" else _color(1.0, 0.5, 0.0)
                marker = _sphere(point.position, (2 * POINT_M,) * 3, color)
                out.append(
                    (prefix + "target", SceneUpdate(entities=[_entity("target", ns, spheres=[marker])]))
                )
        elif isinstance(message, RobotState):
            out.append((prefix + "tf", self._transforms(message, ns)))
        return out

    @staticmethod
    def _hand(frame: TrackerFrame, state: _Cell, ns: int) -> SceneUpdate:
        yellow = _color(1.0, 0.8, 0.2)
        trail = LinePrimitive(
            type=LinePrimitiveLineType.LineStrip, pose=_pose((0, 0, 0)), thickness=0.005,
            points=[Point3(x=p[0], y=p[1], z=p[2]) for p in state.trail], color=yellow,
        )  # fmt: skip
        hand = _sphere(frame.hand, (HAND_M,) * 3, yellow)
        return SceneUpdate(entities=[_entity("hand", ns, spheres=[hand], lines=[trail])])

    @staticmethod
    def _prediction(prediction: HandPrediction, ns: int) -> SceneUpdate:
        size = [4 * math.sqrt(max(v, 0.0)) for v in prediction.variance]  # 2σ each way on every axis
        spheres = [
            _sphere(prediction.mean, (HAND_M,) * 3, _color(0.8, 0.3, 1.0)),
            _sphere(prediction.mean, size, _color(0.8, 0.3, 1.0, 0.2)),
        ]
        return SceneUpdate(entities=[_entity("predicted_hand", ns, spheres=spheres)])

    def _transforms(self, state: RobotState, ns: int) -> FrameTransforms:
        transforms = link_transforms(self._base, state.joints, ns) if state.joints else []
        prop = np.eye(4)
        if state.tcp_orientation is not None:
            prop[:3, :3] = Rotation.from_quat(state.tcp_orientation).as_matrix()
        prop[:3, 3] = state.prop_position
        transforms.append(_transform(ns, WORLD, "prop", prop))
        return FrameTransforms(transforms=transforms)
