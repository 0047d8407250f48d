"""The trajectory library: every ordered pair, every limit held at 1 kHz, clearance, the cache."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from schemas.scene import load_scene
from services.executor.library import Library, Limits, load_or_build, peak_tcp_speed, robot_side
from services.executor.robot import ClearanceBound, SimUR5
from services.kinematics import ur5
from services.stack import REPO

pytestmark = pytest.mark.unit
SCENE = load_scene()
CACHE = REPO / "run" / "cache"  # shared with the executor: built once per clone (~1.5 min)


def test_every_ordered_pair_has_a_trajectory_or_is_named_unsafe(library: Library) -> None:
    ids = [p.id for p in SCENE.points]
    pairs = {(a, b) for a in ids for b in ids if a != b}
    assert set(library.segments) | set(library.unsafe) == pairs
    assert not set(library.segments) & set(library.unsafe)
    assert library.unsafe == {}, library.unsafe  # with this scene every pair can be made safe


def test_segments_run_between_the_point_configurations_from_rest_to_rest(library: Library) -> None:
    for (a, b), seg in library.segments.items():
        assert np.allclose(seg.q[0], library.configurations[a], atol=1e-9)
        assert np.allclose(seg.q[-1], library.configurations[b], atol=1e-9)
        assert np.abs(seg.q[1] - seg.q[0]).max() < 1e-3 and np.abs(seg.q[-1] - seg.q[-2]).max() < 1e-3


def test_zone_speeds_and_joint_limits_hold_at_1_khz(library: Library) -> None:
    for (a, b), seg in library.segments.items():
        zone = Limits().vm_m_s if robot_side(SCENE, a) and robot_side(SCENE, b) else Limits().vr_m_s
        assert seg.speed_limit_m_s == zone
        assert peak_tcp_speed(SCENE, seg.t, seg.q, 1000.0) <= zone + 1e-9, (a, b)
        fine = np.arange(0.0, seg.duration_s, 0.001)
        joints = np.column_stack([np.interp(fine, seg.t, seg.q[:, j]) for j in range(6)])
        assert (np.abs(np.diff(joints, axis=0)) * 1000).max() <= ur5.JOINT_SPEED_RAD_S + 1e-9
        assert np.abs(joints).max() <= ur5.JOINT_LIMIT_RAD


def _reach_bound_m(sim: SimUR5) -> float:
    """A bound on the distance from any joint's axis to any point of the links beyond it, at any
    configuration: the chain's joint-to-joint offsets summed, plus the farthest corner of any link's
    bounding box from that link's frame (the distance from a frame to its link's shapes does not
    depend on the pose, and a box holds the shapes). Read from pybullet, apart from
    ``ur5.reach_bounds``, which the executor's own ``ClearanceBound`` certifies with."""
    pb, body, client = sim.pb, sim.body, sim.client
    links = range(pb.getNumJoints(body, physicsClientId=client))
    origin = {i: np.array(pb.getLinkState(body, i, physicsClientId=client)[4]) for i in links}
    offsets = 0.0
    for i in links:
        parent = pb.getJointInfo(body, i, physicsClientId=client)[16]
        offsets += float(np.linalg.norm(origin[i] - origin[parent])) if parent >= 0 else 0.0
    extent = 0.0
    for i in links:
        low, high = (np.array(c) for c in pb.getAABB(body, i, physicsClientId=client))
        corners = np.array(
            [[x, y, z] for x in (low[0], high[0]) for y in (low[1], high[1]) for z in (low[2], high[2])]
        )
        extent = max(extent, float(np.linalg.norm(corners - origin[i], axis=1).max()))
    return offsets + extent


def _worst_clearance(
    segments: list[tuple[tuple[int, int], np.ndarray, np.ndarray, float]], floor_m: float
) -> tuple[float, tuple[int, int] | None, int, int]:
    """The smallest clearance placed over ``segments`` (pair, t, q, duration), every millisecond
    held above ``floor_m``; how many milliseconds there are, how many were placed (in a simulation of
    this process's own). The brute force, every millisecond placed, found the same 0.057 m on 1 → 11.

    A millisecond is placed, or certified by the last one placed: a point of a revolute chain moves
    at most ``R · Σ|q̇_j|`` (``R``: ``_reach_bound_m``), so from a clearance ``c`` the clearance is at
    least ``c − R·L1`` after a joint path of L1 length ``L1``, and every millisecond where that stays
    above ``floor_m`` holds without a placement. Where the margin is small, every millisecond is
    placed. Each placement also checks the bound against the last: it must hold between them."""
    sim = SimUR5(SCENE)
    worst: tuple[float, tuple[int, int] | None] = (np.inf, None)
    total = placed = 0
    try:
        sim.place(np.zeros(6))
        reach = _reach_bound_m(sim)
        for pair, t, q, duration_s in segments:
            fine = np.arange(0.0, duration_s, 0.001)
            joints = np.column_stack([np.interp(fine, t, q[:, j]) for j in range(6)])
            path = np.concatenate([[0.0], np.cumsum(np.abs(np.diff(joints, axis=0)).sum(axis=1))]) * reach
            total += len(fine)
            i, last = 0, None
            while i < len(fine):
                sim.place(joints[i])
                clearance = min(sim.human_clearance_m(), ClearanceBound.QUERY_M)
                placed += 1
                if last is not None:  # the bound between two placements, as measured
                    assert abs(clearance - last[1]) <= path[i] - path[last[0]] + 1e-6, (pair, i)
                last = (i, clearance)
                if clearance < worst[0]:
                    worst = (clearance, pair)
                # the first millisecond after i the bound cannot certify (≥ i + 1)
                margin = clearance - floor_m - ClearanceBound.MARGIN_M  # pybullet's numerics
                i = max(i + 1, int(np.searchsorted(path, path[i] + margin, side="right")))
    finally:
        sim.close()
    return worst[0], worst[1], total, placed


def test_clearance_from_the_human_sphere_holds_at_1_khz_in_simulation(library: Library) -> None:
    """Every trajectory, every millisecond (~1.3 M of them), each placed in simulation or certified
    by a bound on the arm's motion from the last one placed."""
    segments = [(pair, seg.t, seg.q, seg.duration_s) for pair, seg in library.segments.items()]
    floor = Limits().min_clearance_m
    worst, pair, total, placed = _worst_clearance(segments, floor)
    print(f"\nsmallest clearance placed: {worst:.3f} m on {pair} ({placed} of {total} ms placed)")
    assert total > 1_000_000  # every segment's every millisecond went through the loop
    assert worst >= floor


def test_the_cache_is_reused_and_keyed_by_scene(library: Library, tmp_path: Path) -> None:
    started = time.monotonic()
    again = load_or_build(SCENE, CACHE)
    assert time.monotonic() - started < 5
    assert {k: s.duration_s for k, s in again.segments.items()} == {
        k: s.duration_s for k, s in library.segments.items()
    }
    from services.executor.library import cache_key

    moved = SCENE.model_copy(update={"prop_tilt_deg": 55.0})
    assert cache_key(moved, Limits()) != cache_key(SCENE, Limits())


def test_a_route_by_way_of_a_safe_point_is_recorded_and_kept_in_the_cache(
    library: Library, tmp_path: Path
) -> None:
    from services.executor.library import _load, _save, tcp_positions

    routed = {pair: seg.via for pair, seg in library.segments.items() if seg.via}
    assert routed, "no segment goes by way of a safe point"
    assert routed[(1, 14)] == (20,)  # 1 → 14: the straight prop line and joint path fail
    safe = {p.id for p in SCENE.safe}
    for (a, b), via in routed.items():
        assert len(via) == 1 and via[0] in safe and via[0] not in (a, b)
        tcp = tcp_positions(SCENE, library.segments[(a, b)].q)  # the prop passes the safe point
        assert np.linalg.norm(tcp - np.array(SCENE.point(via[0]).position), axis=1).min() < 0.01
    _save(library, tmp_path / "library.npz")
    again = _load(tmp_path / "library.npz")
    assert {pair: seg.via for pair, seg in again.segments.items()} == {
        pair: seg.via for pair, seg in library.segments.items()
    }


def _peak_reference(t: np.ndarray, q: np.ndarray, rate_hz: float = 1000.0) -> float:
    """``peak_tcp_speed`` as it was: every 1 kHz step through ``tcp_positions``."""
    from services.executor.library import tcp_positions

    fine = np.arange(0.0, t[-1], 1.0 / rate_hz)
    joints = np.column_stack([np.interp(fine, t, q[:, j]) for j in range(6)])
    tcp = tcp_positions(SCENE, joints)
    return float((np.linalg.norm(np.diff(tcp, axis=0), axis=1) * rate_hz).max()) if len(fine) > 1 else 0.0


def test_the_peak_tcp_speed_is_exactly_the_step_by_step_one(library: Library) -> None:
    rng = np.random.default_rng(4)
    cases = [(seg.t, seg.q) for seg in list(library.segments.values())[::5]]
    for _ in range(100):
        n = int(rng.integers(2, 300))
        t = np.concatenate([[0.0], np.cumsum(rng.uniform(0.001, 0.02, n - 1))])
        cases.append((t, np.cumsum(rng.normal(0.0, 0.02, (n, 6)), axis=0)))
    for t, q in cases:
        assert peak_tcp_speed(SCENE, t, q) == _peak_reference(t, q)  # bit for bit


def test_the_certified_path_check_decides_as_the_full_one(library: Library) -> None:
    from services.executor.library import _path_check
    from services.executor.robot import ClearanceBound

    sim = SimUR5(SCENE)
    try:
        refused = 0
        for pair in [(2, 12), (12, 2), (2, 24), (24, 11), (1, 14), (5, 20)]:
            waypoints = library.segments[pair].q
            for minimum in (0.05, 0.11, 0.2):
                limits = Limits(min_clearance_m=minimum)
                full = _path_check(sim, SCENE, waypoints, limits)
                fast = _path_check(sim, SCENE, waypoints, limits, ClearanceBound(sim), reasons_in_order=False)
                ordered = _path_check(sim, SCENE, waypoints, limits, ClearanceBound(sim))
                assert (full[0] < minimum) == (fast[0] < minimum) == (ordered[0] < minimum), (pair, minimum)
                assert ordered[1] == full[1]
                if full[0] >= minimum:  # accepted: a lower bound of the smallest clearance
                    assert ordered[0] <= full[0] + 1e-12 and fast[0] <= full[0] + 1e-12
                refused += full[0] < minimum
        assert refused > 3
    finally:
        sim.close()
