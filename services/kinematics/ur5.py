"""The UR5 (CB3) as data: DH chain, forward and inverse kinematics, and its URDF.

Standard DH, T_i = Rz(θ_i)·Tz(d_i)·Tx(a_i)·Rx(α_i), with Universal Robots' published CB3 values.
The URDF is written from the same table, so pybullet's forward kinematics is the DH chain:
link k (k = 1…6) is DH frame k−1 turned by joint k, and joint k+1's origin is row k's fixed
part Tz(d)·Tx(a)·Rx(α); the fixed ``flange`` link is DH frame 6. Inverse kinematics is the
exact closed form of ``ur-analytic-ik`` (same CB3 table), with the solution nearest the current
configuration taken so a motion never flips shoulder, elbow or wrist.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from services.files import write_atomically

D = (0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823)
A = (0.0, -0.425, -0.39225, 0.0, 0.0, 0.0)
ALPHA = (math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0)
JOINT_LIMIT_RAD = 2 * math.pi
JOINT_SPEED_RAD_S = math.radians(180.0)
# Universal Robots' published link masses, kg (base, shoulder, upper arm, forearm, wrists 1–3)
MASSES = (4.0, 3.7, 8.393, 2.275, 1.219, 1.219, 0.1879)
LINK_RADIUS_M = (0.075, 0.06, 0.06, 0.05, 0.045, 0.045, 0.04)
JOINTS = ("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3")
PROP_SIZE_M = 0.08  # edge of the prop block
STEM_RADIUS_M = 0.015  # the stem from the flange to the prop block


def dh_row(theta: float, d: float, a: float, alpha: float) -> np.ndarray:
    ct, st, ca, sa = math.cos(theta), math.sin(theta), math.cos(alpha), math.sin(alpha)
    return np.array(
        [
            [ct, -st * ca, st * sa, a * ct],
            [st, ct * ca, -ct * sa, a * st],
            [0.0, sa, ca, d],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def forward(q: np.ndarray | tuple[float, ...]) -> np.ndarray:
    """Flange pose in the base frame (4×4) for joint angles ``q`` (rad)."""
    t = np.eye(4)
    for i in range(6):
        t = t @ dh_row(float(q[i]), D[i], A[i], ALPHA[i])
    return t


def forward_many(q: np.ndarray) -> np.ndarray:
    """``forward`` for N configurations at once: (N, 6) → (N, 4, 4)."""
    q = np.atleast_2d(q)
    t = np.broadcast_to(np.eye(4), (len(q), 4, 4)).copy()
    for i in range(6):
        ct, st = np.cos(q[:, i]), np.sin(q[:, i])
        ca, sa = math.cos(ALPHA[i]), math.sin(ALPHA[i])
        row = np.zeros((len(q), 4, 4))
        row[:, 0, 0], row[:, 0, 1], row[:, 0, 2], row[:, 0, 3] = ct, -st * ca, st * sa, A[i] * ct
        row[:, 1, 0], row[:, 1, 1], row[:, 1, 2], row[:, 1, 3] = st, ct * ca, -ct * sa, A[i] * st
        row[:, 2, 1], row[:, 2, 2], row[:, 2, 3] = sa, ca, D[i]
        row[:, 3, 3] = 1.0
        t = t @ row
    return t


def point_position(
    q: np.ndarray | list[float] | tuple[float, ...], point: tuple[float, float, float]
) -> tuple[float, float, float]:
    """A point fixed in the flange frame, in the base frame: ``forward(q) @ point``, position
    only, in plain floats (a few µs: for per-period bookkeeping, not for planning)."""
    x, y, z = point
    for i in range(5, -1, -1):
        ct, st = math.cos(q[i]), math.sin(q[i])
        ca, sa = _COS_ALPHA[i], _SIN_ALPHA[i]
        x, y, z = (
            ct * x - st * ca * y + st * sa * z + A[i] * ct,
            st * x + ct * ca * y - ct * sa * z + A[i] * st,
            sa * y + ca * z + D[i],
        )
    return x, y, z


def point_positions(q: np.ndarray, point: tuple[float, float, float]) -> np.ndarray:
    """``point_position`` for (N, 6) configurations at once, (N, 3): several times faster than
    ``forward_many`` (3-vectors, not 4×4 products) and equal to it to rounding."""
    q = np.atleast_2d(q)
    # a point on the last joint's axis (the prop centre) does not turn with it: no cos, sin there
    on_axis = point[0] == 0.0 and point[1] == 0.0 and A[5] == 0.0
    turning = q[:, :5] if on_axis else q
    cos, sin = np.cos(turning), np.sin(turning)
    x, y, z = (np.full(len(q), c, dtype=float) for c in point)
    for i in range(5, -1, -1):
        if i == 5 and on_axis:
            x, y, z = x, y, z + D[5]  # x = y = 0: the turn leaves the point where it is
            continue
        ct, st = cos[:, i], sin[:, i]
        # the rotation about x by α (exactly 0 or ±π/2 in the CB3 table: a swap of y and z)
        if ALPHA[i] == 0.0:
            u, w = y, z
        elif ALPHA[i] == math.pi / 2:
            u, w = -z, y
        elif ALPHA[i] == -math.pi / 2:
            u, w = z, -y
        else:
            u, w = _COS_ALPHA[i] * y - _SIN_ALPHA[i] * z, _SIN_ALPHA[i] * y + _COS_ALPHA[i] * z
        if A[i] != 0.0:
            x = x + A[i]
        x, y, z = ct * x - st * u, st * x + ct * u, w + D[i] if D[i] != 0.0 else w
    return np.column_stack([x, y, z])


_COS_ALPHA = tuple(math.cos(a) for a in ALPHA)
_SIN_ALPHA = tuple(math.sin(a) for a in ALPHA)


def reach_bounds(prop_offset: tuple[float, float, float], prop_size_m: float = PROP_SIZE_M) -> np.ndarray:
    """r_k (k = 1…6): an upper bound on the distance from joint k's axis to any point of what the
    joint moves (links k…6, flange, stem and prop block of ``urdf``), in every configuration.

    A point P of link m ≥ k lies within its part's radius of a point C on that link's fixed
    offset (the cylinder's axis), and C is reached from joint k's origin O_k along the chain's
    offsets k…m, so |P − O_k| ≤ Σ_{i≥k} |(a_i, d_i)| + radius; the prop block's points lie within
    its half-diagonal of its centre, |prop_offset| beyond the flange. O_k is on the axis, so the
    distance to the axis is at most |P − O_k|. 5 cm more covers pybullet's collision margins.
    So when the joints move from q to q′ (along the straight joint line), no point of the arm
    moves more than Σ_k r_k·|q′_k − q_k|, and neither does any distance to a fixed obstacle."""
    chain = np.cumsum([math.hypot(A[i], D[i]) for i in range(6)][::-1])[::-1]  # Σ_{i≥k}
    offset = math.hypot(*prop_offset)
    part = max(offset + math.sqrt(3) * prop_size_m / 2, offset + STEM_RADIUS_M, *LINK_RADIUS_M[1:])
    return chain + part + 0.05


def pose(position: tuple[float, float, float] | np.ndarray, rotation: np.ndarray) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = rotation
    t[:3, 3] = position
    return t


def inverse(target: np.ndarray, near: np.ndarray) -> np.ndarray | None:
    """The joint solution for flange pose ``target`` nearest ``near`` (each joint wrapped to
    within π of it, then kept inside the ±2π limits); None if the pose is out of reach."""
    from ur_analytic_ik import ur5  # the exact closed form, CB3 parameters

    solutions = ur5.inverse_kinematics(np.ascontiguousarray(target, dtype=float))
    if not solutions:
        return None
    q = np.array(solutions, dtype=float)
    q = q[np.isfinite(q).all(axis=1)]
    if len(q) == 0:
        return None
    q = near + (q - near + math.pi) % (2 * math.pi) - math.pi  # the nearest turn of each joint
    q = np.where(np.abs(q) > JOINT_LIMIT_RAD, q - np.sign(q) * 2 * math.pi, q)  # back inside ±2π
    return q[int(np.argmin(np.abs(q - near).max(axis=1)))]


def _rpy_of_z_to(direction: np.ndarray) -> tuple[float, float, float]:
    """Roll-pitch-yaw of a frame whose z axis points along ``direction`` (for cylinders)."""
    x, y, z = direction / np.linalg.norm(direction)
    pitch = math.atan2(math.hypot(x, y), z)
    yaw = math.atan2(y, x)
    return 0.0, pitch, yaw


def _cylinder(radius: float, start: np.ndarray, end: np.ndarray) -> str:
    length = float(np.linalg.norm(end - start))
    mid = (start + end) / 2
    r, p, y = _rpy_of_z_to(end - start) if length > 1e-9 else (0.0, 0.0, 0.0)
    geometry = f'<geometry><cylinder radius="{radius}" length="{max(length, 1e-3):.6f}"/></geometry>'
    origin = f'<origin xyz="{mid[0]:.6f} {mid[1]:.6f} {mid[2]:.6f}" rpy="{r:.6f} {p:.6f} {y:.6f}"/>'
    return f"<visual>{origin}{geometry}</visual><collision>{origin}{geometry}</collision>"


def _inertial(mass: float, radius: float, length: float, centre: np.ndarray) -> str:
    length = max(length, 2 * radius)
    ixx = mass * (3 * radius**2 + length**2) / 12  # a solid cylinder's, about its centre
    izz = mass * radius**2 / 2
    c = centre
    return (
        f'<inertial><origin xyz="{c[0]:.6f} {c[1]:.6f} {c[2]:.6f}"/><mass value="{mass}"/>'
        f'<inertia ixx="{ixx:.6g}" iyy="{ixx:.6g}" izz="{izz:.6g}" ixy="0" ixz="0" iyz="0"/></inertial>'
    )


def _origin(t: np.ndarray) -> str:
    r = t[:3, :3]
    roll = math.atan2(r[2, 1], r[2, 2])
    pitch = math.atan2(-r[2, 0], math.hypot(r[2, 1], r[2, 2]))
    yaw = math.atan2(r[1, 0], r[0, 0])
    x, y, z = t[:3, 3]
    return f'<origin xyz="{x:.9f} {y:.9f} {z:.9f}" rpy="{roll:.12f} {pitch:.12f} {yaw:.12f}"/>'


def urdf(prop_offset: tuple[float, float, float], prop_size_m: float = PROP_SIZE_M) -> str:
    """The UR5 with a six-sided prop block fixed on the flange at ``prop_offset`` (flange frame).

    Links: ``base_link`` (= DH frame 0), ``link1`` … ``link6`` (as above), ``flange`` (DH frame 6)
    and ``prop``. Each link's collision geometry is a
    cylinder along its fixed DH offset (d along z, then a along x).
    """
    parts = ['<?xml version="1.0"?>', '<robot name="ur5_cb3">']
    base_geometry = _cylinder(LINK_RADIUS_M[0], np.zeros(3), np.array([0.0, 0.0, 0.02]))
    parts.append(
        f'<link name="base_link">{base_geometry}'
        f"{_inertial(MASSES[0], LINK_RADIUS_M[0], 0.02, np.array([0, 0, 0.01]))}</link>"
    )
    previous = "base_link"
    fixed = np.eye(4)  # joint 1 sits on the base frame
    for i in range(6):
        link = f"link{i + 1}"
        # link i+1 spans its row's fixed offset: from its origin to (a, 0, d) rotated by nothing
        end = np.array([A[i], 0.0, D[i]])
        length = float(np.linalg.norm(end))
        geometry = _cylinder(LINK_RADIUS_M[i + 1], np.zeros(3), end) if length > 1e-9 else ""
        parts.append(
            f'<link name="{link}">{geometry}'
            f"{_inertial(MASSES[i + 1], LINK_RADIUS_M[i + 1], length, end / 2)}</link>"
        )
        parts.append(
            f'<joint name="{JOINTS[i]}" type="revolute"><parent link="{previous}"/><child link="{link}"/>'
            f'{_origin(fixed)}<axis xyz="0 0 1"/>'
            f'<limit lower="{-JOINT_LIMIT_RAD}" upper="{JOINT_LIMIT_RAD}" velocity="{JOINT_SPEED_RAD_S}"'
            f' effort="150"/></joint>'
        )
        fixed = dh_row(0.0, D[i], A[i], ALPHA[i])
        previous = link
    parts.append(
        '<link name="flange"><inertial><mass value="0.001"/>'
        '<inertia ixx="1e-7" iyy="1e-7" izz="1e-7" ixy="0" ixz="0" iyz="0"/></inertial></link>'
    )
    parts.append(
        f'<joint name="flange_fixed" type="fixed"><parent link="{previous}"/><child link="flange"/>'
        f"{_origin(fixed)}</joint>"
    )
    s = prop_size_m / 2
    ox, oy, oz = prop_offset
    stem = (
        _cylinder(STEM_RADIUS_M, np.zeros(3), np.array(prop_offset))
        if math.dist(prop_offset, (0, 0, 0)) > s
        else ""
    )
    block = (
        f'<visual><origin xyz="{ox} {oy} {oz}"/><geometry><box size="{2 * s} {2 * s} {2 * s}"/></geometry>'
        f'</visual><collision><origin xyz="{ox} {oy} {oz}"/><geometry><box size="{2 * s} {2 * s} {2 * s}"/>'
        "</geometry></collision>"
    )
    parts.append(f'<link name="prop">{stem}{block}{_inertial(0.3, s, 2 * s, np.array(prop_offset))}</link>')
    parts.append(
        '<joint name="prop_fixed" type="fixed"><parent link="flange"/><child link="prop"/>'
        '<origin xyz="0 0 0"/></joint>'
    )
    parts.append("</robot>")
    return "\n".join(parts)


def write_urdf(path: Path, prop_offset: tuple[float, float, float]) -> Path:
    """Written atomically: forked evaluation workers share one directory and may write the same
    file while another loads it."""
    text = urdf(prop_offset).encode()
    return write_atomically(path, lambda out: out.write(text))
