"""The robot the executor drives: an interface shaped like ur_rtde's, and a pybullet UR5 behind it.

``RobotInterface`` names the calls of ur_rtde's ``RTDEControlInterface`` (``moveJ``, ``servoJ``,
``stopJ``) and ``RTDEReceiveInterface`` (``getActualQ``, ``getActualQd``, ``getActualTCPPose``)
that the executor uses, with their argument order and units, so a real UR5 over RTDE can take the
simulation's place. ``SimUR5`` is the pybullet UR5 (URDF from ``ur5.py``) in the scene's frame;
its time is simulated: ``servoJ(q, …, time)`` moves toward q for ``time`` seconds, never faster
than the joint speed limit, and ``moveJ`` plays a synchronised trapezoid to q.
"""

from __future__ import annotations

import functools
import math
import tempfile
from pathlib import Path
from typing import Protocol

import numpy as np
from scipy.spatial.transform import Rotation

from schemas.scene import Scene
from services.executor import ur5

CONTROL_HZ = 125.0  # the UR5's control rate
HOME_Q = np.array([0.0, -math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, 0.0])


class RobotInterface(Protocol):
    """The ur_rtde calls the executor makes (rad, rad/s, rad/s², s; poses as x, y, z, rx, ry, rz)."""

    def moveJ(self, q: list[float], speed: float = 1.05, acceleration: float = 1.4) -> bool: ...

    def servoJ(
        self,
        q: list[float],
        speed: float,
        acceleration: float,
        time: float,
        lookahead_time: float,
        gain: float,
    ) -> bool: ...

    def stopJ(self, a: float = 2.0) -> None: ...

    def getActualQ(self) -> list[float]: ...

    def getActualQd(self) -> list[float]: ...

    def getActualTCPPose(self) -> list[float]: ...


def base_transform(scene: Scene) -> np.ndarray:
    """Robot base in the scene frame (its placement is a scene parameter)."""
    c, s = math.cos(scene.robot.yaw_rad), math.sin(scene.robot.yaw_rad)
    return ur5.pose(scene.robot.position, np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]))


@functools.lru_cache(maxsize=8)
def _scene_to_base(scene: Scene) -> np.ndarray:
    return np.linalg.inv(base_transform(scene))


def presentation_pose(scene: Scene, position: tuple[float, float, float]) -> np.ndarray:
    """The flange pose (robot base frame) that puts the prop's centre at ``position`` (scene
    frame): flange z towards the point's azimuth from the base, ``prop_tilt_deg`` below horizontal,
    flange x in the vertical plane through it."""
    local = _scene_to_base(scene) @ np.array([*position, 1.0])
    phi = math.atan2(local[1], local[0])
    beta = math.radians(scene.prop_tilt_deg)
    z = np.array([math.cos(phi) * math.cos(beta), math.sin(phi) * math.cos(beta), -math.sin(beta)])
    x = -np.array([math.cos(phi) * math.sin(beta), math.sin(phi) * math.sin(beta), math.cos(beta)])
    rotation = np.column_stack([x, np.cross(z, x), z])
    return ur5.pose(local[:3] - rotation @ np.array(scene.prop_offset), rotation)


def point_configurations(scene: Scene, near: np.ndarray = HOME_Q) -> dict[int, np.ndarray]:
    """Joint angles presenting the prop at every scene point, all nearest one configuration (so all
    share one shoulder/elbow/wrist branch). Raises naming the points out of reach."""
    out: dict[int, np.ndarray] = {}
    unreachable = []
    for point in scene.points:
        q = ur5.inverse(presentation_pose(scene, point.position), near)
        if q is None:
            unreachable.append(point.id)
        else:
            out[point.id] = q
    if unreachable:
        raise ValueError(
            f"points {unreachable} cannot be reached with prop offset {scene.prop_offset} and tilt"
            f" {scene.prop_tilt_deg} deg"
        )
    return out


def axis_angle(rotation: np.ndarray) -> tuple[float, float, float]:
    """A rotation matrix as UR's rotation vector (rx, ry, rz)."""
    rx, ry, rz = Rotation.from_matrix(rotation).as_rotvec()
    return (float(rx), float(ry), float(rz))


_URDF_DIR = tempfile.TemporaryDirectory(prefix="hapticflow-ur5-")  # removed at exit


@functools.lru_cache(maxsize=8)
def _urdf_for(prop_offset: tuple[float, float, float]) -> Path:
    """One URDF file per prop offset for the whole process (every simulated arm and twin)."""
    name = "ur5-" + "_".join(f"{c:.6f}" for c in prop_offset) + ".urdf"
    return ur5.write_urdf(Path(_URDF_DIR.name) / name, prop_offset)


class SimUR5:
    """The UR5 in pybullet (DIRECT, headless), positions set kinematically as a position-controlled
    arm tracks them; self-collision and the human sphere are in the same world for checks."""

    def __init__(self, scene: Scene, q0: np.ndarray = HOME_Q, urdf_dir: Path | None = None) -> None:
        import pybullet as pb

        self.pb = pb
        self.scene = scene
        self.client = pb.connect(pb.DIRECT)
        path = (
            ur5.write_urdf(urdf_dir / "ur5.urdf", scene.prop_offset)
            if urdf_dir is not None
            else _urdf_for(scene.prop_offset)
        )
        base = base_transform(scene)
        orientation = pb.getQuaternionFromEuler((0.0, 0.0, scene.robot.yaw_rad))
        self.body = pb.loadURDF(
            str(path),
            basePosition=tuple(base[:3, 3]),
            baseOrientation=orientation,
            useFixedBase=True,
            flags=pb.URDF_USE_SELF_COLLISION,
            physicsClientId=self.client,
        )
        self.links = {
            pb.getJointInfo(self.body, j, physicsClientId=self.client)[12].decode(): j
            for j in range(pb.getNumJoints(self.body, physicsClientId=self.client))
        }
        # chain segment of each pybullet link index: base −1 → 0, link k → k, flange and prop → 6
        self._segment = {-1: 0, **{j: min(j + 1, 6) for j in self.links.values()}}
        human = pb.createCollisionShape(
            pb.GEOM_SPHERE, radius=scene.human.radius, physicsClientId=self.client
        )
        self.human = pb.createMultiBody(
            0, human, basePosition=scene.human.centre, physicsClientId=self.client
        )
        self.q = np.array(q0, dtype=float)
        self.qd = np.zeros(6)
        self.time_s = 0.0
        self._apply()

    # -- ur_rtde-shaped calls -------------------------------------------------------------------

    def servoJ(
        self,
        q: list[float],
        speed: float = 0.0,
        acceleration: float = 0.0,
        time: float = 0.008,
        lookahead_time: float = 0.1,
        gain: float = 300,
    ) -> bool:
        """Move toward ``q`` for ``time`` s (UR: one 125 Hz control period), joint speed clipped to
        the UR5's limit; ``speed``/``acceleration``/``lookahead``/``gain`` are unused, as on UR."""
        if time <= 0:
            raise ValueError(f"servoJ time must be positive, got {time}")
        target = np.asarray(q, dtype=float)
        step = np.clip(target - self.q, -ur5.JOINT_SPEED_RAD_S * time, ur5.JOINT_SPEED_RAD_S * time)
        self.qd = step / time
        self.q = self.q + step
        self.time_s += time
        self._apply()
        return True

    def moveJ(self, q: list[float], speed: float = 1.05, acceleration: float = 1.4) -> bool:
        """A synchronised trapezoid to ``q`` (every joint starts and stops together), played at
        125 Hz; ``speed`` and ``acceleration`` are the leading joint's limits, as on UR."""
        target = np.asarray(q, dtype=float)
        distance = float(np.max(np.abs(target - self.q)))
        if distance < 1e-12:
            return True
        speed = min(speed, ur5.JOINT_SPEED_RAD_S)
        t_acc = speed / acceleration
        if acceleration * t_acc**2 > distance:  # triangular profile
            t_acc = math.sqrt(distance / acceleration)
            speed = acceleration * t_acc
        duration = 2 * t_acc + (distance - acceleration * t_acc**2) / speed
        start, previous = self.q.copy(), 0.0
        for k in range(1, math.ceil(duration * CONTROL_HZ) + 1):
            t = min(k / CONTROL_HZ, duration)
            if t < t_acc:
                done = 0.5 * acceleration * t**2
            elif t > duration - t_acc:
                done = distance - 0.5 * acceleration * (duration - t) ** 2
            else:
                done = 0.5 * acceleration * t_acc**2 + speed * (t - t_acc)
            self.servoJ(list(start + (target - start) * (done / distance)), time=t - previous)
            previous = t
        self.qd = np.zeros(6)
        return True

    def stopJ(self, a: float = 2.0) -> None:
        """Decelerate to rest, the fastest joint at ``a`` rad/s² and the others in proportion (the
        path is kept), played at 125 Hz."""
        fastest = float(np.max(np.abs(self.qd)))
        if fastest == 0:
            return
        v0, duration = self.qd.copy(), fastest / a
        previous = 0.0
        for k in range(1, math.ceil(duration * CONTROL_HZ) + 1):
            t = min(k / CONTROL_HZ, duration)
            # position along v(t) = v0·(1 − t/T), integrated over this period
            moved = v0 * ((t - previous) - (t**2 - previous**2) / (2 * duration))
            self.servoJ(list(self.q + moved), time=t - previous)
            previous = t
        self.qd = np.zeros(6)
        self._apply()

    def getActualQ(self) -> list[float]:
        return [float(v) for v in self.q]

    def getActualQd(self) -> list[float]:
        return [float(v) for v in self.qd]

    def getActualTCPPose(self) -> list[float]:
        """The prop centre (the TCP) in the robot base frame, with UR's rotation vector."""
        t = ur5.forward(self.q)
        tcp = t @ ur5.pose(self.scene.prop_offset, np.eye(3))
        return [*map(float, tcp[:3, 3]), *axis_angle(tcp[:3, :3])]

    # -- simulation ---------------------------------------------------------------------------

    def place(self, q: np.ndarray | list[float]) -> None:
        """Put the arm at ``q`` at rest (for geometry queries: a twin of a real or simulated arm)."""
        self.q = np.array(q, dtype=float)
        self.qd = np.zeros(6)
        self._apply()

    def link_pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """World position and rotation of a URDF link (pybullet's own forward kinematics)."""
        state = self.pb.getLinkState(
            self.body, self.links[name], computeForwardKinematics=True, physicsClientId=self.client
        )
        return np.array(state[4]), np.array(self.pb.getMatrixFromQuaternion(state[5])).reshape(3, 3)

    def prop_position(self) -> np.ndarray:
        """The prop's centre in the scene frame (the prop link is the flange frame)."""
        position, rotation = self.link_pose("prop")
        return position + rotation @ np.array(self.scene.prop_offset)

    def human_clearance_m(self) -> float:
        """Shortest distance from any robot link (prop included) to the human sphere."""
        closest = self.pb.getClosestPoints(self.body, self.human, 10.0, physicsClientId=self.client)
        return min((c[8] for c in closest), default=math.inf)

    def self_collision(self) -> bool:
        """Contact between links that are not neighbours in the chain (flange and prop are rigid
        parts of the last link)."""
        contacts = self.pb.getClosestPoints(self.body, self.body, 0.0, physicsClientId=self.client)
        return any(abs(self._segment[c[3]] - self._segment[c[4]]) > 1 for c in contacts)

    def close(self) -> None:
        self.pb.disconnect(self.client)

    def _apply(self) -> None:
        for j in range(6):
            self.pb.resetJointState(
                self.body, j, float(self.q[j]), float(self.qd[j]), physicsClientId=self.client
            )
