"""The trajectory library: a time-parameterised joint trajectory for every ordered pair of points.

Built before the run, as the paper's were (§IV-D), and cached on disk (rebuilt when the scene or
the limits change). Each segment carries the prop along the straight line between the two points
(IK at every 2 cm, each solution nearest the last: no flips), or, where that line leaves the
reach, along the straight joint-space path between the points' configurations (one elbow branch
for all, ``robot.point_configurations``); it is checked along the way for self-collision and
clearance from the human sphere, and time-parameterised with toppra (time-optimal under
constraints) so that:

- the TCP (the prop's centre) moves at most Vm = 0.4 m/s when both ends lie on the robot's side of
  the partition plane, at most Vr = 0.25 m/s otherwise (Table 3's velocity modulation);
- every joint stays within the UR5's 180°/s and the acceleration limit.

The TCP speed bound is given to toppra as a joint velocity limit that varies along the path:
|q̇ᵢ| ≤ V·|q′ᵢ(s)|/|p′(s)| for every joint is exactly ṡ ≤ V/|p′(s)|.
Pairs that cannot be made safe are kept, by name, in ``Library.unsafe``.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import multiprocessing
import os
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from schemas.scene import Scene
from services.executor.robot import (
    CONTROL_HZ,
    ClearanceBound,
    SimUR5,
    point_configurations,
    presentation_pose,
)
from services.files import write_atomically
from services.kinematics import ur5
from services.safety.profiles import (
    DEFAULT_PROFILE,
    ProfileKind,
    SpeedProfile,
    allowed_speeds,
    load_profile,
    person_of,
)

LIBRARY_VERSION = 5  # 4: each segment's route is kept; 5: speed profiles
DEFAULT_CACHE = Path(__file__).resolve().parents[2] / "run" / "cache"  # not in git; one build per clone


@dataclass(frozen=True)
class Limits:
    vm_m_s: float = 0.4  # TCP speed, both ends on the robot's side (Table 3)
    vr_m_s: float = 0.25  # TCP speed otherwise (Table 3)
    joint_speed_rad_s: float = ur5.JOINT_SPEED_RAD_S
    joint_accel_rad_s2: float = 2.5
    min_clearance_m: float = 0.05  # robot (prop included) to the human sphere's surface
    check_step_m: float = 0.005  # TCP travel between collision checks along a path
    stop_decel_rad_s2: float = 2.0  # the executor's stop (stopJ) of the fastest joint
    profile: SpeedProfile | None = None  # None: the paper's zones above; else its numbers rule

    @classmethod
    def of(cls, profile: SpeedProfile, min_clearance_m: float = 0.05) -> Limits:
        """The limits a speed profile sets (the paper's: the defaults above, which it repeats)."""
        zones = profile.kind is ProfileKind.ZONES
        return cls(
            vm_m_s=profile.robot_side_m_s if zones else cls.vm_m_s,
            vr_m_s=profile.person_side_m_s if zones else cls.vr_m_s,
            joint_speed_rad_s=profile.joint_speed_rad_s,
            joint_accel_rad_s2=profile.joint_accel_rad_s2,
            min_clearance_m=min_clearance_m,
            stop_decel_rad_s2=profile.stop_decel_rad_s2,
            profile=None if zones and profile.name == DEFAULT_PROFILE else profile,
        )

    def speed_profile(self) -> SpeedProfile:
        """The profile these limits keep (the paper's zones: one made of ``vm_m_s``, ``vr_m_s``)."""
        if self.profile is not None:
            return self.profile
        return SpeedProfile(
            DEFAULT_PROFILE,
            ProfileKind.ZONES,
            self.joint_speed_rad_s,
            self.joint_accel_rad_s2,
            self.stop_decel_rad_s2,
            robot_side_m_s=self.vm_m_s,
            person_side_m_s=self.vr_m_s,
        )

    @property
    def profile_name(self) -> str:
        return DEFAULT_PROFILE if self.profile is None else self.profile.name


def limits_for(profile: str, min_clearance_m: float = 0.05) -> Limits:
    """The limits of a named (or filed) speed profile; ``ProfileError`` if it cannot be used."""
    return Limits.of(load_profile(profile), min_clearance_m)


# (N, 3) prop positions (base frame) and each one's lever (the prop's speed over its fastest joint's,
# m/rad) → the speed allowed there, m/s
SpeedOf = Callable[[np.ndarray, np.ndarray], np.ndarray]
Speed = float | SpeedOf  # a zone's one speed, or a profile's speed by position


@dataclass(frozen=True)
class Segment:
    start: int | None  # None: planned online from where the robot stood between points
    end: int
    speed_limit_m_s: float
    t: np.ndarray  # sample times at 125 Hz, s (last = duration)
    q: np.ndarray  # joint positions at those times, rad
    min_clearance_m: float
    via: tuple[int, ...] = ()  # safe points the route passes through (two prop lines by way of one)
    guarded: bool = False  # its speed by position left to the executor's online guard (``online_segment``)

    @property
    def duration_s(self) -> float:
        return float(self.t[-1])


@dataclass
class Library:
    segments: dict[tuple[int, int], Segment]
    unsafe: dict[tuple[int, int], str]
    configurations: dict[int, np.ndarray]

    def segment(self, start: int, end: int) -> Segment:
        try:
            return self.segments[(start, end)]
        except KeyError:
            why = self.unsafe.get((start, end), "no such points")
            raise KeyError(f"no trajectory {start}→{end}: {why}") from None


def robot_side(scene: Scene, point: int) -> bool:
    """True if the point lies on the robot's side of the partition plane (or on it: safe points)."""
    return scene.partition.signed_distance(scene.point(point).position) >= -scene.safe_plane_tolerance_m


def tcp_position(scene: Scene, q: np.ndarray) -> np.ndarray:
    """Prop centre in the robot base frame."""
    return (ur5.forward(q) @ np.array([*scene.prop_offset, 1.0]))[:3]


def tcp_positions(scene: Scene, q: np.ndarray) -> np.ndarray:
    """Prop centres for (N, 6) configurations, (N, 3)."""
    return (ur5.forward_many(q) @ np.array([*scene.prop_offset, 1.0]))[:, :3]


WAYPOINT_SPACING_M = 0.02  # IK along a prop line every 2 cm


def _steps(pa: np.ndarray, pb: np.ndarray) -> int:
    return max(4, math.ceil(float(np.linalg.norm(pb - pa)) / WAYPOINT_SPACING_M))


def cartesian_path(scene: Scene, qa: np.ndarray, pa: np.ndarray, pb: np.ndarray) -> np.ndarray | None:
    """Joint waypoints carrying the prop along the straight line pa → pb (scene frame), each the
    IK solution nearest the one before (no flips); None if some point of the line is out of reach."""
    waypoints = [qa]
    for s in np.linspace(0.0, 1.0, _steps(pa, pb) + 1)[1:]:
        q = ur5.inverse(presentation_pose(scene, tuple(pa + s * (pb - pa))), waypoints[-1])
        if q is None or np.max(np.abs(q - waypoints[-1])) > 0.5:  # a jump: a singularity on the way
            return None
        waypoints.append(q)
    return np.array(waypoints)


def _via(scene: Scene, qa: np.ndarray, pa: np.ndarray, pb: np.ndarray, via: int) -> np.ndarray | None:
    """Two prop lines, pa → safe point ``via`` → pb."""
    pv = np.array(scene.point(via).position)
    first = cartesian_path(scene, qa, pa, pv)
    if first is None:
        return None
    second = cartesian_path(scene, first[-1], pv, pb)
    return None if second is None else np.vstack([first, second[1:]])


def _parameterise(
    scene: Scene,
    waypoints: np.ndarray,
    speed: Speed,
    limits: Limits,
    start_velocity: np.ndarray | None = None,
    ss: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Time-optimal timing of the spline through ``waypoints`` (at path positions ``ss``, default
    evenly spaced) under the TCP speed and joint limits, from rest or (``start_velocity``) from
    the joint velocities the arm has, projected on the path's tangent, to rest."""
    import toppra
    import toppra.algorithm as algorithm
    import toppra.constraint as constraint

    toppra.setup_logging("WARNING")
    if ss is None:
        ss = np.linspace(0.0, 1.0, len(waypoints))
    path = toppra.SplineInterpolator(ss, waypoints)
    grid = np.linspace(0.0, 1.0, 201)
    tcp = tcp_positions(scene, np.asarray(path(grid)))
    dp_ds = np.linalg.norm(np.gradient(tcp, grid, axis=0), axis=1)
    if callable(speed):  # V(s): the profile's there, the prop's lever from the path's tangent
        dq_ds = np.abs(np.asarray(path(grid, 1))).max(axis=1)
        v_grid = speed(tcp, dp_ds / np.maximum(dq_ds, 1e-12))
    else:
        v_grid = np.full(len(grid), speed)

    def joint_limits(s: float) -> np.ndarray:
        # ṡ ≤ V(s)/|p′(s)| written as |q̇ᵢ| = |q′ᵢ(s)|·ṡ ≤ |q′ᵢ(s)|·V(s)/|p′(s)| for every joint
        tcp_bound = float(np.interp(s, grid, v_grid)) / max(float(np.interp(s, grid, dp_ds)), 1e-9)
        dq = np.abs(path(np.array([s]), 1)[0])
        upper = np.minimum(limits.joint_speed_rad_s, np.maximum(dq, 1e-12) * tcp_bound)
        return np.column_stack([-upper, upper])

    instance = algorithm.TOPPRA(
        [
            constraint.JointVelocityConstraintVarying(joint_limits),
            constraint.JointAccelerationConstraint(np.full(6, limits.joint_accel_rad_s2)),
        ],
        path,
        gridpoints=grid,
        parametrizer="ParametrizeConstAccel",
    )
    sd_start = 0.0
    if start_velocity is not None:
        tangent = np.asarray(path(np.array([0.0]), 1)[0])
        sd_start = max(0.0, float(start_velocity @ tangent) / max(float(tangent @ tangent), 1e-12))
    trajectory = instance.compute_trajectory(sd_start, 0.0)
    if trajectory is None:
        raise RuntimeError("toppra found no parameterisation")
    duration = float(trajectory.duration)
    t = np.append(np.arange(0.0, duration, 1.0 / CONTROL_HZ), duration)
    return t, np.asarray(trajectory(t))


def peak_tcp_speed(scene: Scene, t: np.ndarray, q: np.ndarray, rate_hz: float = 1000.0) -> float:
    """Largest TCP speed of a sampled trajectory, resampled at ``rate_hz`` (linear in joints)."""
    fine = np.arange(0.0, t[-1], 1.0 / rate_hz)
    if len(fine) <= 1:
        return 0.0
    joints = np.column_stack([np.interp(fine, t, q[:, j]) for j in range(6)])
    # every step's speed from the position-only FK (equal to ``tcp_positions``' to ~1e-12 m/s),
    # then the steps that can be the fastest from ``tcp_positions`` (row by row the same values
    # as on the whole array): the exact peak at a fraction of the cost
    fast = ur5.point_positions(joints, scene.prop_offset)
    approx = np.linalg.norm(fast[1:] - fast[:-1], axis=1) * rate_hz
    steps = np.flatnonzero(approx >= approx.max() - PEAK_MARGIN_M_S)
    ends = tcp_positions(scene, joints[np.concatenate([steps, steps + 1])])
    before, after = ends[: len(steps)], ends[len(steps) :]
    return float((np.linalg.norm(after - before, axis=1) * rate_hz).max())


PEAK_MARGIN_M_S = 1e-8  # far above the two FKs' difference in a 1 kHz step's speed (~1e-12 m/s)


def peak_speed_ratio(
    scene: Scene, t: np.ndarray, q: np.ndarray, speed_of: SpeedOf, rate_hz: float = 1000.0
) -> float:
    """Largest ratio of a 1 kHz step's TCP speed to the speed allowed at the step's middle."""
    fine = np.arange(0.0, t[-1], 1.0 / rate_hz)
    if len(fine) <= 1:
        return 0.0
    joints = np.column_stack([np.interp(fine, t, q[:, j]) for j in range(6)])
    tcp = ur5.point_positions(joints, scene.prop_offset)
    steps = np.linalg.norm(tcp[1:] - tcp[:-1], axis=1)
    turns = np.abs(joints[1:] - joints[:-1]).max(axis=1)
    lever = steps / np.maximum(turns, 1e-12)
    return float((steps * rate_hz / speed_of((tcp[1:] + tcp[:-1]) / 2, lever)).max())


def time_parameterise(
    scene: Scene, waypoints: np.ndarray, speed: Speed, limits: Limits
) -> tuple[np.ndarray, np.ndarray]:
    """``_parameterise``, checked at 1 kHz: toppra holds the bounds at its grid points and may pass
    them by ~2 % between; a segment that does is redone with its bound lowered by the excess."""
    if callable(speed):
        return _time_parameterise_field(scene, waypoints, speed, limits)
    target = speed
    for _ in range(5):
        t, q = _parameterise(scene, waypoints, target, limits)
        peak = peak_tcp_speed(scene, t, q)
        if peak <= speed:
            return t, q
        target *= 0.995 * speed / peak
    raise RuntimeError(f"could not keep the TCP under {speed} m/s (peak {peak:.4f})")


def _scaled(speed_of: SpeedOf, factor: float) -> SpeedOf:
    return lambda points, lever: factor * speed_of(points, lever)


def _time_parameterise_field(
    scene: Scene, waypoints: np.ndarray, speed_of: SpeedOf, limits: Limits
) -> tuple[np.ndarray, np.ndarray]:
    """``time_parameterise`` under a speed that varies with the prop's position."""
    factor = 1.0
    for _ in range(5):
        t, q = _parameterise(scene, waypoints, _scaled(speed_of, factor), limits)
        ratio = peak_speed_ratio(scene, t, q, speed_of)
        if ratio <= 1.0:
            return t, q
        factor *= 0.995 / ratio
    raise RuntimeError(f"could not keep the TCP under the profile's speed (peak {ratio:.4f} of it)")


def _pieces(scene: Scene, waypoints: np.ndarray, step_m: float) -> tuple[np.ndarray, np.ndarray]:
    """TCP travel between consecutive waypoints and the number of clearance checks each span
    gets (one every ``step_m``), the FK of all waypoints at once. Where a count could depend on
    the last bits of the length, the length is recomputed waypoint by waypoint, as it always was."""
    tcp = tcp_positions(scene, waypoints)
    lengths = np.linalg.norm(tcp[1:] - tcp[:-1], axis=1)
    ratio = lengths / step_m
    for k in np.flatnonzero(np.abs(ratio - np.round(ratio)) < 1e-6):
        lengths[k] = float(
            np.linalg.norm(tcp_position(scene, waypoints[k + 1]) - tcp_position(scene, waypoints[k]))
        )
    counts = np.maximum(1, np.ceil(lengths / step_m).astype(int))
    return lengths, counts


def _path_check(
    sim: SimUR5,
    scene: Scene,
    waypoints: np.ndarray,
    limits: Limits,
    certifier: ClearanceBound | None = None,
    collision_step_m: float = 0.0,
    reasons_in_order: bool = True,
) -> tuple[float, bool]:
    """Smallest human clearance along the path (joint-linear between waypoints, checked every
    ``check_step_m`` of TCP travel), and whether it self-collides (checked at the waypoints —
    the library's are 2 cm apart — or, with ``collision_step_m``, at waypoints no more than that
    much TCP travel apart, and at the end: a self-collision check costs ~2 clearance checks).
    The path is refused at the first span that fails either check: the clearance returned is the
    smallest up to there. With ``certifier``, clearance checks it certifies are not made (the
    clearance returned is then the smallest of the measured values and the certified bounds, up
    to the first pose too close: a lower bound, below the minimum exactly when the path comes
    too close). With
    ``reasons_in_order`` off, a path that comes too close is refused without looking for a
    self-collision before that point (the path is refused either way; only the reason given
    could differ)."""
    if len(waypoints) < 2:
        return math.inf, False
    minimum = limits.min_clearance_m
    lengths, counts = _pieces(scene, waypoints, limits.check_step_m)
    # clearance, span by span, up to the first span that comes too close
    smallest = np.full(len(lengths), math.inf)  # smallest clearance up to each span
    last = len(lengths) - 1
    if certifier is None:
        clearance = math.inf
        for k, (qa, qb) in enumerate(itertools.pairwise(waypoints)):
            for s in np.linspace(0.0, 1.0, int(counts[k]) + 1):
                sim.place(qa + s * (qb - qa))
                clearance = min(clearance, sim.human_clearance_m())
            smallest[k] = clearance
            if clearance < minimum:
                last = k
                break
    else:  # the same poses, all at once
        fractions = {c: np.linspace(0.0, 1.0, c + 1) for c in set(counts.tolist())}
        s = np.concatenate([fractions[c] for c in counts.tolist()])
        span = np.repeat(np.arange(len(counts)), counts + 1)
        qa, qb = waypoints[:-1][span], waypoints[1:][span]
        values = certifier.along(qa + s[:, None] * (qb - qa), minimum)
        running = np.minimum.accumulate(values)
        ends = np.cumsum(counts + 1) - 1  # each span's last pose
        done = np.searchsorted(ends, len(values) - 1)  # the span the check stopped in (or the last)
        smallest[:done] = running[ends[:done]]
        smallest[done] = running[-1]
        if running[-1] < minimum:
            last = int(done)
    if smallest[last] < minimum and not reasons_in_order:
        return float(smallest[last]), False
    # self-collision at the end of every span up to there (or every collision_step_m of travel)
    travel = 0.0
    for k in range(last + 1):
        travel += float(lengths[k])
        if k < last and collision_step_m > 0 and travel + float(lengths[k + 1]) <= collision_step_m:
            continue  # the next waypoint is still within collision_step_m of the last check
        travel = 0.0
        qa, qb = waypoints[k], waypoints[k + 1]
        sim.place(qa + 1.0 * (qb - qa))  # the span's last sample, as placed for its clearance
        if sim.self_collision():
            return float(smallest[k]), True
    return float(smallest[last]), False


def plan(
    scene: Scene,
    sim: SimUR5,
    qa: np.ndarray,
    pa: np.ndarray,
    end: int,
    configurations: dict[int, np.ndarray],
    speed: Speed,
    limits: Limits,
    certifier: ClearanceBound | None = None,
) -> tuple[np.ndarray, np.ndarray, float, tuple[int, ...]] | str:
    """A safe trajectory (t, q, clearance, via) from configuration ``qa`` (prop at ``pa``) to
    point ``end``, or why there is none. Tried in order: the prop on a straight line; the
    straight joint path; two prop lines by way of each safe point (``via``: that point, else
    empty). With ``certifier`` the clearance checks it certifies are skipped (``_path_check``)."""
    qb, pb = configurations[end], np.array(scene.point(end).position)
    candidates: Iterator[tuple[np.ndarray | None, tuple[int, ...]]] = itertools.chain(
        ((cartesian_path(scene, qa, pa, pb), ()), (np.linspace(qa, qb, _steps(pa, pb) + 1), ())),
        ((_via(scene, qa, pa, pb, sp.id), (sp.id,)) for sp in scene.safe if sp.id != end),
    )
    reasons = []
    for waypoints, via in candidates:
        if waypoints is None or not np.allclose(waypoints[-1], qb, atol=1e-6):
            reasons.append("the straight prop line leaves the reach")
            continue
        clearance, collides = _path_check(
            sim, scene, waypoints, limits, certifier, reasons_in_order=certifier is None
        )
        if collides:
            reasons.append("self-collision on the way")
        elif clearance < limits.min_clearance_m:
            reasons.append(f"{clearance:.3f} m from the human sphere (< {limits.min_clearance_m} m)")
        else:
            try:
                t, q = time_parameterise(scene, waypoints, speed, limits)
            except RuntimeError as err:  # toppra finds none from some stopped states: try the next
                reasons.append(str(err))
                continue
            return t, q, clearance, via
    return "; ".join(reasons)


def online_segment(
    scene: Scene,
    sim: SimUR5,
    q: np.ndarray,
    qd: np.ndarray,
    end: int,
    configurations: dict[int, np.ndarray],
    speed: Speed,
    limits: Limits,
    jerk_rad_s3: float = 40.0,
    certifier: ClearanceBound | None = None,
) -> Segment | str:
    """A jerk-limited trajectory (ruckig) from the current state (q, qd) to point ``end``, at rest
    there, keeping the joint limits and the TCP under ``speed``; checked for clearance at every
    125 Hz sample (with ``certifier``: those it does not certify) and for self-collision every 2 cm
    of TCP travel and at the end, the library's resolution. Ruckig bounds joints, not the TCP:
    where the TCP would pass ``speed``, the joint speed bound is lowered by the excess and the
    trajectory recomputed. A speed that varies with the prop's position is kept here at its
    fastest (the profile's cap), and the segment is ``guarded``: the executor's online speed
    guard slows each control period to what the profile allows where the prop is (the paper's
    zones too: Vr wherever the path is on the person's side). Lowering the joint bound for the
    whole path by its worst place would slow all of it."""
    from ruckig import InputParameter, Result, Ruckig, Trajectory

    qb = configurations[end]
    bound = limits.joint_speed_rad_s
    speed = nominal_speed(speed, limits)
    for _ in range(8):
        otg, inp, trajectory = Ruckig(6), InputParameter(6), Trajectory(6)
        inp.current_position, inp.current_velocity, inp.current_acceleration = list(q), list(qd), [0.0] * 6
        inp.target_position, inp.target_velocity, inp.target_acceleration = list(qb), [0.0] * 6, [0.0] * 6
        # ruckig needs the start inside the bounds: never below the current joint speeds
        inp.max_velocity = list(np.maximum(bound, np.abs(qd) + 1e-9))
        inp.max_acceleration = [limits.joint_accel_rad_s2] * 6
        inp.max_jerk = [jerk_rad_s3] * 6
        if otg.calculate(inp, trajectory) not in (Result.Working, Result.Finished):
            return "ruckig found no trajectory"
        duration = float(trajectory.duration)
        t = np.append(np.arange(0.0, duration, 1.0 / CONTROL_HZ), duration)
        samples = np.array([trajectory.at_time(float(x))[0] for x in t])
        peak = peak_tcp_speed(scene, t, samples)
        if peak <= speed + 1e-9:
            break
        bound = bound * 0.98 * speed / peak
    else:
        return "could not keep the TCP under the profile's speed"
    clearance = _checked_online(sim, scene, samples, limits, certifier)
    if isinstance(clearance, str):
        return clearance
    return Segment(None, end, speed, t, samples, clearance, guarded=True)


def _checked_online(
    sim: SimUR5, scene: Scene, samples: np.ndarray, limits: Limits, certifier: ClearanceBound | None
) -> float | str:
    """A path planned online, checked as the library's are: its smallest clearance, or why not."""
    clearance, collides = _path_check(
        sim, scene, samples, limits, certifier, collision_step_m=WAYPOINT_SPACING_M, reasons_in_order=False
    )
    if collides:
        return "self-collision on the way"
    if clearance < limits.min_clearance_m:
        return f"{clearance:.3f} m from the human sphere (< {limits.min_clearance_m} m)"
    return clearance


def braked_segment(
    scene: Scene,
    sim: SimUR5,
    q: np.ndarray,
    qd: np.ndarray,
    end: int,
    configurations: dict[int, np.ndarray],
    speed: Speed,
    limits: Limits,
    certifier: ClearanceBound | None = None,
) -> Segment | str:
    """The other way to retarget a moving arm: brake along its motion as the executor's stop does
    (the fastest joint at ``stop_decel_rad_s2``, the others in proportion), then the library's
    planner from where it stands (the prop on a straight line, toppra's time-optimal timing under
    the profile), played as one segment. Where the new point lies behind, or ruckig's joint path
    would carry the prop the long way round at a low speed, this is the faster one."""
    fastest = float(np.abs(qd).max())
    duration = fastest / limits.stop_decel_rad_s2
    tb = np.append(np.arange(0.0, duration, 1.0 / CONTROL_HZ), duration) if duration > 0 else np.zeros(1)
    brake = q + qd * (tb - tb**2 / (2 * duration))[:, None] if duration > 0 else q[None, :]
    stop = brake[-1]
    here = np.array(person_of(scene).point_from_base(tcp_point(scene, stop)))
    found = plan(scene, sim, stop, here, end, configurations, speed, limits, certifier)
    if isinstance(found, str):
        return found
    t, samples, clearance, via = found
    if len(brake) > 1:
        braking = _checked_online(sim, scene, brake, limits, certifier)
        if isinstance(braking, str):
            return braking
        clearance = min(clearance, braking)
    times = np.concatenate([tb, duration + t[1:]])
    joints = np.vstack([brake, samples[1:]])
    return Segment(None, end, nominal_speed(speed, limits), times, joints, clearance, via, guarded=True)


def tcp_point(scene: Scene, q: np.ndarray) -> tuple[float, float, float]:
    """``tcp_position`` as plain floats (base frame)."""
    x, y, z = tcp_position(scene, q)
    return (float(x), float(y), float(z))


def nominal_speed(speed: Speed, limits: Limits) -> float:
    """A segment's speed bound as one figure: the zone's, or the profile's fastest anywhere."""
    return limits.speed_profile().cap_m_s if callable(speed) else speed


def segment_speed(
    scene: Scene, a: tuple[float, float, float], b: tuple[float, float, float], limits: Limits
) -> Speed:
    """What a segment from ``a`` to ``b`` keeps: the paper's zone speed, or the profile's speed at
    every position (against the person's modelled pose)."""
    profile = limits.profile
    if profile is None or profile.kind is ProfileKind.ZONES:
        return zone_speed(scene, a, b, limits)
    person = person_of(scene)
    return lambda points, lever: allowed_speeds(profile, person, person.from_base(points), None, lever)


def online_speed(
    scene: Scene, a: tuple[float, float, float], b: tuple[float, float, float], limits: Limits
) -> SpeedOf:
    """What a path planned online (from where the arm is) keeps: ``segment_speed``, and with the
    paper's zones also Vr wherever the path itself is on the person's side (a joint-space path
    between two points on the robot's side may cross the plane; the library's lines do not)."""
    speed = segment_speed(scene, a, b, limits)
    if callable(speed):
        return speed
    person = person_of(scene)
    normal, tolerance = np.asarray(scene.partition.normal), scene.safe_plane_tolerance_m

    def zones(points: np.ndarray, lever: np.ndarray) -> np.ndarray:
        side = person.from_base(points) @ normal - scene.partition.offset
        return np.where(side >= -tolerance, speed, min(speed, limits.vr_m_s))

    return zones


def zone_speed(
    scene: Scene, a: tuple[float, float, float], b: tuple[float, float, float], limits: Limits
) -> float:
    """Vm when both ends lie on the robot's side of the partition plane (or on it), else Vr."""
    tol = scene.safe_plane_tolerance_m
    robot = all(scene.partition.signed_distance(p) >= -tol for p in (a, b))
    return limits.vm_m_s if robot else limits.vr_m_s


PAIRS_PER_WORKER = 40  # fewer and one process plans them sooner than several start


def build(
    scene: Scene,
    limits: Limits = Limits(),
    pairs: Iterable[tuple[int, int]] | None = None,
    workers: int | None = None,
) -> Library:
    """Every ordered pair's segment (``pairs``: only those, a library for a test or a look), the
    pairs shared out over ``workers`` processes (default: one per core), each with a simulation
    of its own: each pair is planned on its own, so the library is the same however many."""
    ids = sorted(point_configurations(scene))
    every = [(a, b) for a in ids for b in ids if a != b] if pairs is None else list(pairs)
    # a worker costs a process start and a simulation (~1 s); a pair's planning ~0.1 s
    workers = min(workers or os.cpu_count() or 1, len(every) // PAIRS_PER_WORKER)
    if workers <= 1:
        return _build(scene, limits, every)
    context = multiprocessing.get_context("spawn")  # pybullet's state is per process: none inherited
    with ProcessPoolExecutor(workers, mp_context=context) as pool:
        parts = list(
            pool.map(
                _build, [scene] * workers, [limits] * workers, [every[i::workers] for i in range(workers)]
            )
        )
    segments = {k: v for part in parts for k, v in part.segments.items()}
    unsafe = {k: v for part in parts for k, v in part.unsafe.items()}
    order = {pair: i for i, pair in enumerate(every)}  # the serial build's order
    return Library(
        dict(sorted(segments.items(), key=lambda kv: order[kv[0]])),
        dict(sorted(unsafe.items(), key=lambda kv: order[kv[0]])),
        parts[0].configurations,
    )


def _build(scene: Scene, limits: Limits, pairs: Iterable[tuple[int, int]]) -> Library:
    configurations = point_configurations(scene)
    wanted = set(pairs)
    sim = SimUR5(scene)
    segments: dict[tuple[int, int], Segment] = {}
    unsafe: dict[tuple[int, int], str] = {}
    try:
        ids = sorted(configurations)
        for a in ids:
            for b in ids:
                if a == b or (a, b) not in wanted:
                    continue
                pa, pb = scene.point(a).position, scene.point(b).position
                speed = segment_speed(scene, pa, pb, limits)
                found = plan(scene, sim, configurations[a], np.array(pa), b, configurations, speed, limits)
                if isinstance(found, str):
                    unsafe[(a, b)] = found
                else:
                    segments[(a, b)] = Segment(a, b, nominal_speed(speed, limits), *found)
    finally:
        sim.close()
    return Library(segments, unsafe, configurations)


def cache_key(scene: Scene, limits: Limits) -> str:
    """The library's key: the scene and every limit (the speed profile's numbers included)."""
    text = json.dumps([LIBRARY_VERSION, scene.model_dump(mode="json"), asdict(limits)], sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def link_named(cache_dir: Path, key: str, name: str) -> str:
    """``trajectories-<name>.npz`` beside the keyed file, a link to it (replaced at once): the
    default scene's library of a speed profile by the profile's name, for a reader that cannot
    compute the key (the ros2 adapter, the rosbag2 export)."""
    link = cache_dir / f"trajectories-{name}.npz"
    staging = cache_dir / f".{link.name}.{os.getpid()}"
    staging.unlink(missing_ok=True)
    staging.symlink_to(f"trajectories-{key}.npz")
    os.replace(staging, link)
    return f"{link.name} -> trajectories-{key}.npz"


def load_or_build(scene: Scene, cache_dir: Path, limits: Limits = Limits()) -> Library:
    """The library from ``cache_dir`` if it was built for this scene and these limits, else built
    and saved there."""
    path = cache_dir / f"trajectories-{cache_key(scene, limits)}.npz"
    if path.exists():
        return _load(path)
    library = build(scene, limits)
    _save(library, path)
    return library


def _save(library: Library, path: Path) -> None:
    arrays: dict[str, np.ndarray] = {}
    segments = []
    for (a, b), seg in library.segments.items():
        arrays[f"t_{a}_{b}"], arrays[f"q_{a}_{b}"] = seg.t, seg.q
        segments.append([a, b, seg.speed_limit_m_s, seg.min_clearance_m, list(seg.via)])
    for point, q in library.configurations.items():
        arrays[f"config_{point}"] = q
    meta = {"unsafe": [[a, b, why] for (a, b), why in library.unsafe.items()], "segments": segments}
    arrays["meta"] = np.array(json.dumps(meta))
    # processes building the same library at once must not share a partial file
    write_atomically(path, lambda out: np.savez(out, allow_pickle=False, **arrays))


def _load(path: Path) -> Library:
    with np.load(path) as data:
        meta = json.loads(str(data["meta"]))
        segments = {
            (a, b): Segment(a, b, speed, data[f"t_{a}_{b}"], data[f"q_{a}_{b}"], clearance, tuple(via))
            for a, b, speed, clearance, via in meta["segments"]
        }
        configurations = {int(k.split("_")[1]): data[k] for k in data.files if k.startswith("config_")}
    unsafe = {(a, b): why for a, b, why in meta["unsafe"]}
    return Library(segments, unsafe, configurations)


PAPER_EXAMPLE_PAIRS = ((2, 12), (12, 11), (2, 24), (24, 11))  # the segments of the paper's §VI-A


def summary_figures(
    library: Library, pairs: tuple[tuple[int, int], ...] = PAPER_EXAMPLE_PAIRS
) -> dict[str, Any]:
    """The library's figures: counts, durations, clearance, and the named segments."""
    durations = np.array([seg.duration_s for seg in library.segments.values()])
    return {
        "segments": len(library.segments),
        "unsafe": {f"{a}->{b}": why for (a, b), why in sorted(library.unsafe.items())},
        "duration_median_s": float(np.median(durations)),
        "duration_max_s": float(durations.max()),
        "min_clearance_m": min(seg.min_clearance_m for seg in library.segments.values()),
        "pairs": [
            {
                "from": a,
                "to": b,
                "duration_s": library.segments[(a, b)].duration_s,
                "speed_limit_m_s": library.segments[(a, b)].speed_limit_m_s,
                "min_clearance_m": library.segments[(a, b)].min_clearance_m,
            }
            for a, b in pairs
            if (a, b) in library.segments
        ],
    }


def summary(library: Library, pairs: tuple[tuple[int, int], ...] = PAPER_EXAMPLE_PAIRS) -> str:
    f = summary_figures(library, pairs)
    lines = [
        f"{f['segments']} segments, {len(f['unsafe'])} unsafe; duration median"
        f" {f['duration_median_s']:.2f} s, max {f['duration_max_s']:.2f} s; smallest clearance"
        f" {f['min_clearance_m']:.3f} m"
    ]
    lines += [f"unsafe {pair}: {why}" for pair, why in f["unsafe"].items()]
    lines += [
        f"{p['from']}→{p['to']}: {p['duration_s']:.2f} s at ≤ {p['speed_limit_m_s']} m/s,"
        f" clearance {p['min_clearance_m']:.3f} m"
        for p in f["pairs"]
    ]
    return "\n".join(lines)
