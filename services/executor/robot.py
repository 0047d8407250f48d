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
from pathlib import Path
from typing import Protocol

import numpy as np

from schemas.scene import Scene
from services.executor.world import World, WorldPool, base_transform, connect
from services.kinematics import ur5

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
    """A rotation matrix as UR's rotation vector (rx, ry, rz): axis times angle, angle in [0, π].

    The angle is atan2(|v|, tr − 1) with v = (r₂₁ − r₁₂, …) = 2 sin θ · axis (accurate at every
    angle). Below π/2 the vector is v·θ/|v| (θ/|v| → 1/2 as θ → 0); above, where v loses its
    precision, the axis comes from the symmetric part, (R + Rᵀ)/2 − cos θ·I = (1 − cos θ)·axis·axisᵀ,
    its sign from v."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = rotation.tolist()
    vx, vy, vz = r21 - r12, r02 - r20, r10 - r01
    norm = math.sqrt(vx * vx + vy * vy + vz * vz)  # 2 sin θ
    trace_1 = r00 + r11 + r22 - 1.0  # 2 cos θ
    angle = math.atan2(norm, trace_1)
    if trace_1 >= 0.0:  # θ ≤ π/2
        scale = angle / norm if norm > 1e-12 else 0.5 + norm * norm / 48.0  # θ/(2 sin θ) ≈ ½ + θ²/12
        return (vx * scale, vy * scale, vz * scale)
    cos = trace_1 / 2.0
    one_minus = 1.0 - cos
    diagonal = ((r00 - cos) / one_minus, (r11 - cos) / one_minus, (r22 - cos) / one_minus)
    off = ((r01 + r10) / (2.0 * one_minus), (r02 + r20) / (2.0 * one_minus), (r12 + r21) / (2.0 * one_minus))
    i = max(range(3), key=lambda k: diagonal[k])
    if i == 0:
        k0 = math.sqrt(max(diagonal[0], 0.0))
        axis = (k0, off[0] / k0, off[1] / k0)
    elif i == 1:
        k1 = math.sqrt(max(diagonal[1], 0.0))
        axis = (off[0] / k1, k1, off[2] / k1)
    else:
        k2 = math.sqrt(max(diagonal[2], 0.0))
        axis = (off[1] / k2, off[2] / k2, k2)
    length = math.sqrt(axis[0] ** 2 + axis[1] ** 2 + axis[2] ** 2)
    sign = -1.0 if axis[0] * vx + axis[1] * vy + axis[2] * vz < 0.0 else 1.0
    scale = sign * angle / length
    return (axis[0] * scale, axis[1] * scale, axis[2] * scale)


class SimUR5:
    """The UR5 in pybullet (DIRECT, headless), positions set kinematically as a position-controlled
    arm tracks them; self-collision and the human sphere are in the same world for checks. The
    pybullet world is made on first use (an arm only driven, never asked for geometry, needs none);
    with a ``pool`` it is the pool's one world of the scene, which every query first sets to this
    arm's joints, so many arms cost one world's memory."""

    def __init__(
        self,
        scene: Scene,
        q0: np.ndarray = HOME_Q,
        urdf_dir: Path | None = None,
        pool: WorldPool | None = None,
    ) -> None:
        import pybullet as pb

        self.pb = pb
        self.scene = scene
        self._urdf_dir = urdf_dir
        self._pool = pool if urdf_dir is None else None  # a URDF of its own is a world of its own
        self._w: World | None = None
        self.q = np.array(q0, dtype=float)
        self.qd = np.zeros(6)
        self.time_s = 0.0

    def _world(self) -> World:
        """The pybullet world, made (or taken from the pool) on first use."""
        if self._w is None:
            pool = self._pool
            self._w = (
                pool.acquire(self.pb, self.scene)
                if pool is not None
                else connect(self.pb, self.scene, self._urdf_dir)
            )
        return self._w

    @property
    def has_world(self) -> bool:
        """Whether the arm holds a pybullet world now (none until geometry is asked, none once released)."""
        return self._w is not None

    @property
    def client(self) -> int:
        return self._world().client

    @property
    def body(self) -> int:
        return self._world().body

    @property
    def human(self) -> int:
        return self._world().human

    @property
    def links(self) -> dict[str, int]:
        return self._world().links

    @property
    def chain_segment(self) -> dict[int, int]:
        """Each pybullet link index's chain segment: base −1 → 0, link k → k, flange and prop → 6."""
        return self._world().segment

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
        limit = ur5.JOINT_SPEED_RAD_S * time
        step = np.minimum(np.maximum(target - self.q, -limit), limit)  # np.clip's values, faster
        self.qd = step / time
        self.q = self.q + step
        self.time_s += time  # pybullet follows on the next geometry query (``_sync``)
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

    def getActualQ(self) -> list[float]:
        return [float(v) for v in self.q]

    def getActualQd(self) -> list[float]:
        return [float(v) for v in self.qd]

    def getActualTCPPose(self) -> list[float]:
        """The prop centre (the TCP) in the robot base frame, with UR's rotation vector (the prop
        frame is the flange's, moved by the prop offset)."""
        tcp = ur5.forward(self.q) @ ur5.pose(self.scene.prop_offset, np.eye(3))
        return [*map(float, tcp[:3, 3]), *axis_angle(tcp[:3, :3])]

    # -- simulation ---------------------------------------------------------------------------

    def place(self, q: np.ndarray | list[float]) -> None:
        """Put the arm at ``q`` at rest (for geometry queries: a twin of a real or simulated arm)."""
        self.q = np.array(q, dtype=float)
        self.qd = np.zeros(6)
        self._apply()

    def link_pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """World position and rotation of a URDF link (pybullet's own forward kinematics)."""
        self._sync()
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
        self._sync()
        closest = self.pb.getClosestPoints(self.body, self.human, 10.0, physicsClientId=self.client)
        return min((c[8] for c in closest), default=math.inf)

    def self_collision(self) -> bool:
        """Contact between links that are not neighbours in the chain (flange and prop are rigid
        parts of the last link). Asked pair by pair: the same contacts as one query of the whole
        body filtered to these pairs, without computing the neighbours' overlaps (~6× faster)."""
        self._sync()
        pb, world = self.pb, self._world()
        body, client = world.body, world.client
        pairs = world.collision_pairs
        return any(pb.getClosestPoints(body, body, 0.0, a, b, physicsClientId=client) for a, b in pairs)

    def release(self) -> None:
        """Free the pybullet world (memory; a shared one once no other arm holds it) and keep the
        arm's state (joints, velocities, time): the next geometry query makes the world again and
        puts the arm back at its joints, so every answer is the one the old world would have given
        (bodies, links and collision pairs are all made anew by ``connect``; geometry depends only
        on the joints)."""
        world, self._w = self._w, None
        if world is None:
            return
        if self._pool is not None:
            self._pool.release(self.pb, self.scene, world)
        else:
            self.pb.disconnect(world.client)

    def close(self) -> None:
        self.release()

    def _sync(self) -> None:
        """Put pybullet at the arm's (q, qd) if it is not there yet (motion commands only set
        them: the simulated arm's time does not need pybullet, its geometry queries do). The
        world says what it holds, so another arm sharing it since is noticed."""
        if self._world().applied != (self.q.tobytes(), self.qd.tobytes()):
            self._apply()

    def _apply(self) -> None:
        world = self._world()
        for j in range(6):
            self.pb.resetJointState(
                world.body, j, float(self.q[j]), float(self.qd[j]), physicsClientId=world.client
            )
        world.applied = (self.q.tobytes(), self.qd.tobytes())


class ClearanceBound:
    """Clearance checks on ``sim`` that pybullet need not make: a pose is certified to keep the
    arm at least ``threshold`` from the human sphere when a pose measured before bounds it so.

    No point of the arm moves more than Σ_k r_k·|q_k − q′_k| between two configurations
    (``ur5.reach_bounds``, r₁ ≈ 1.46 m with the 0.15 m prop), so neither does its distance to the
    (fixed) sphere: clearance(q) ≥ clearance(q′) − Σ_k r_k·|q_k − q′_k|. A pose whose bound from
    one of the last few measured poses is at least the threshold (plus 1 mm for pybullet's
    numerics) passes without a query; any other is measured. A certified pose would have passed
    the real check, so every decision is the one the real checks make."""

    MARGIN_M = 1e-3
    QUERY_M = 10.0  # ``human_clearance_m``'s search distance: an ``inf`` clearance is at least this

    def __init__(self, sim: SimUR5, keep: int = 6) -> None:
        self.sim = sim
        self.reach = ur5.reach_bounds(sim.scene.prop_offset)
        self.keep = keep
        self._q = np.empty((0, 6))
        self._clearance = np.empty(0)
        self.measured = 0  # pybullet queries made (for profiling)
        self.certified = 0

    def measure(self, q: np.ndarray) -> float:
        """The clearance at ``q`` from pybullet (the sim is placed there), remembered."""
        self.sim.place(q)
        clearance = self.sim.human_clearance_m()
        self.measured += 1
        self._q = np.vstack([self._q[-(self.keep - 1) :], np.asarray(q, dtype=float)])
        self._clearance = np.append(self._clearance[-(self.keep - 1) :], min(clearance, self.QUERY_M))
        return clearance

    def along(self, poses: np.ndarray, threshold: float) -> np.ndarray:
        """The clearance of (N, 6) poses, in order, as the checks would take them: each pose
        certified (its value then the bound, ≥ ``threshold``) or measured, stopping after the
        first measured below ``threshold``; the values up to there. A value is below
        ``threshold`` exactly when the pose's real clearance is. (Each pose's bound counts every
        pose measured before it in the run, not only the last few.)"""
        n = len(poses)
        values = np.empty(n)
        if len(self._clearance):
            bounds = (
                self._clearance[:, None] - np.abs(poses[None, :, :] - self._q[:, None, :]) @ self.reach
            ).max(0)
        else:
            bounds = np.full(n, -math.inf)
        i, needed = 0, threshold + self.MARGIN_M
        while i < n:
            short = np.flatnonzero(bounds[i:] < needed)
            j = i + int(short[0]) if len(short) else n
            values[i:j] = bounds[i:j]
            self.certified += j - i
            if j == n:
                break
            values[j] = clearance = self.measure(poses[j])
            if clearance < threshold:
                return values[: j + 1]
            rest = poses[j + 1 :]
            bounds[j + 1 :] = np.maximum(
                bounds[j + 1 :], min(clearance, self.QUERY_M) - np.abs(rest - poses[j]) @ self.reach
            )
            i = j + 1
        return values
