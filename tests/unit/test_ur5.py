"""The UR5 model: URDF forward kinematics against the DH chain, exact IK, every point presented,
the ur_rtde-shaped simulation's limits."""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path
from typing import cast

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from schemas.scene import load_scene
from services.executor.robot import HOME_Q, SimUR5, point_configurations
from services.kinematics import ur5

pytestmark = pytest.mark.unit
SCENE = load_scene()
RNG = np.random.default_rng(3)


@pytest.fixture(scope="module")
def sim() -> Iterator[SimUR5]:
    robot = SimUR5(SCENE)
    yield robot
    robot.close()


def test_urdf_forward_kinematics_is_the_dh_chain(sim: SimUR5) -> None:
    worst = 0.0
    for q in RNG.uniform(-2 * math.pi, 2 * math.pi, (300, 6)):
        sim.place(q)
        position, rotation = sim.link_pose("flange")
        t = ur5.forward(q)
        worst = max(
            worst, float(np.abs(position - t[:3, 3]).max()), float(np.abs(rotation - t[:3, :3]).max())
        )
    assert worst < 1e-6


def test_the_ik_library_uses_the_same_cb3_table() -> None:
    from ur_analytic_ik import ur5 as library

    for q in RNG.uniform(-math.pi, math.pi, (50, 6)):
        assert np.allclose(library.forward_kinematics(*q), ur5.forward(q), atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(q=st.lists(st.floats(-math.pi, math.pi), min_size=6, max_size=6))
def test_ik_round_trip_returns_the_configuration_it_started_near(q: list[float]) -> None:
    q0 = np.array(q)
    if abs(math.sin(q0[4])) < 1e-2 or abs(math.sin(q0[2])) < 1e-2:
        return  # wrist or elbow singularity: the joint angles are not unique there
    found = ur5.inverse(ur5.forward(q0), q0 + 0.01)
    assert found is not None
    assert np.allclose(ur5.forward(found), ur5.forward(q0), atol=1e-9)
    assert np.abs(found - q0).max() < 1e-6


def test_every_scene_point_is_presented_exactly_without_collision(sim: SimUR5) -> None:
    configurations = point_configurations(SCENE)
    assert set(configurations) == {p.id for p in SCENE.points}
    for point_id, q in configurations.items():
        sim.place(q)
        assert np.linalg.norm(sim.prop_position() - np.array(SCENE.point(point_id).position)) < 1e-6
        assert not sim.self_collision(), point_id
        assert sim.human_clearance_m() > 0.05, point_id
    elbows = {math.copysign(1, q[2]) for q in configurations.values()}
    assert len(elbows) == 1  # one elbow branch for every point: no flip between them


def test_servoj_never_exceeds_the_joint_speed_limit(sim: SimUR5) -> None:
    sim.q = HOME_Q.copy()
    sim.servoJ([q + 1.0 for q in HOME_Q], time=0.008)
    assert np.abs(sim.getActualQd()).max() == pytest.approx(ur5.JOINT_SPEED_RAD_S)
    assert np.abs(np.array(sim.getActualQ()) - HOME_Q).max() == pytest.approx(ur5.JOINT_SPEED_RAD_S * 0.008)


def test_movej_arrives_and_stopj_comes_to_rest_along_the_path(sim: SimUR5) -> None:
    sim.q = HOME_Q.copy()
    target = HOME_Q + np.array([0.5, -0.2, 0.3, 0.0, 0.1, -0.4])
    started = sim.time_s
    sim.moveJ(list(target), speed=1.0, acceleration=2.0)
    assert np.allclose(sim.getActualQ(), target, atol=1e-9)
    assert sim.time_s - started == pytest.approx(0.5 / 1.0 + 1.0 / 2.0, abs=0.01)  # trapezoid on joint 1
    sim.q = HOME_Q.copy()
    sim.servoJ(list(target), time=0.1)
    direction = np.array(sim.getActualQd())
    before = np.array(sim.getActualQ())
    sim.stopJ(2.0)
    moved = np.array(sim.getActualQ()) - before
    assert np.allclose(sim.getActualQd(), 0.0)
    assert np.allclose(moved / np.linalg.norm(moved), direction / np.linalg.norm(direction), atol=1e-9)
    fastest = np.abs(direction).max()
    assert np.abs(moved).max() == pytest.approx(fastest**2 / (2 * 2.0), rel=1e-6)


def test_tcp_pose_is_the_prop_centre_in_the_base_frame(sim: SimUR5) -> None:
    q = point_configurations(SCENE)[11]
    sim.place(q)
    x, y, z, *_ = sim.getActualTCPPose()
    assert np.allclose((x, y, z), SCENE.point(11).position, atol=1e-6)  # base at the scene origin


def test_snapshot_renders_the_scene_headless(tmp_path: Path) -> None:
    from PIL import Image

    from services.executor.snapshot import snapshot

    out = snapshot(SCENE, tmp_path / "scene.png", point=2, size=(160, 120))
    pixels = np.asarray(Image.open(out))
    assert pixels.shape == (120, 160, 3)
    red = (pixels[:, :, 0] > 150) & (pixels[:, :, 1] < 140)
    green = (pixels[:, :, 1] > 150) & (pixels[:, :, 0] < 120)
    assert red.sum() > 50 and green.sum() > 3  # the human sphere and the interaction points show


def _rotation(axis: list[float], angle: float) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    a = np.array(axis)
    return Rotation.from_rotvec(a / np.linalg.norm(a) * angle).as_matrix()


_axes = st.lists(st.floats(-1, 1), min_size=3, max_size=3).filter(lambda a: np.linalg.norm(a) > 1e-3)


@settings(max_examples=300, deadline=None)
@given(
    axis=_axes,
    angle=st.one_of(
        st.floats(0.0, math.pi),
        st.floats(0.0, 1e-6),  # near the identity
        st.floats(math.pi - 1e-6, math.pi),  # near a half turn
        st.sampled_from([0.0, math.pi / 2, math.pi]),
    ),
)
def test_rotation_vector_is_scipys(axis: list[float], angle: float) -> None:
    from scipy.spatial.transform import Rotation

    from services.executor.robot import axis_angle

    matrix = _rotation(axis, angle)
    mine = np.array(axis_angle(matrix))
    assert np.linalg.norm(mine) <= math.pi + 1e-12
    assert np.allclose(Rotation.from_rotvec(mine).as_matrix(), matrix, atol=1e-9)  # the same rotation
    theirs = Rotation.from_matrix(matrix).as_rotvec()
    if np.linalg.norm(theirs) < math.pi - 1e-6:  # (at a half turn r and −r are the same rotation)
        assert np.allclose(mine, theirs, atol=1e-9)
    else:
        assert np.allclose(mine, theirs, atol=1e-6) or np.allclose(mine, -theirs, atol=1e-6)


def test_rotation_vector_of_random_rotations_is_scipys() -> None:
    from scipy.spatial.transform import Rotation

    from services.executor.robot import axis_angle

    for rotation in Rotation.random(2000, random_state=5):
        theirs = rotation.as_rotvec()
        assert np.allclose(axis_angle(rotation.as_matrix()), theirs, atol=1e-9)


def test_the_pairwise_self_collision_check_is_the_whole_body_query(sim: SimUR5) -> None:
    """``self_collision`` asks pair by pair; one query of the body, filtered, finds the same."""
    pb = sim.pb
    found = 0
    for q in np.random.default_rng(11).uniform(-math.pi, math.pi, (600, 6)):
        sim.place(q)
        contacts = pb.getClosestPoints(sim.body, sim.body, 0.0, physicsClientId=sim.client)
        whole = any(abs(sim.chain_segment[c[3]] - sim.chain_segment[c[4]]) > 1 for c in contacts)
        assert sim.self_collision() == whole
        found += whole
    assert 50 < found < 550  # both kinds were tried


def test_position_only_forward_kinematics_is_the_dh_chain() -> None:
    q = RNG.uniform(-2 * math.pi, 2 * math.pi, (400, 6))
    prop_offset = cast("tuple[float, float, float]", tuple(SCENE.prop_offset))  # a Vec3: 3 floats
    for point in (prop_offset, (0.03, -0.02, 0.1)):
        expected = (ur5.forward_many(q) @ np.array([*point, 1.0]))[:, :3]
        assert np.allclose(ur5.point_positions(q, point), expected, atol=1e-12)
        assert np.allclose([ur5.point_position(row, point) for row in q[:50]], expected[:50], atol=1e-12)


def test_no_point_of_the_arm_moves_more_than_the_reach_bound(sim: SimUR5) -> None:
    """Clearance to the human sphere changes by at most Σ r_k·|Δq_k| (``ur5.reach_bounds``), for
    small and large joint moves: the bound the clearance certifier relies on."""
    reach = ur5.reach_bounds(SCENE.prop_offset)
    assert reach[0] == pytest.approx(1.4618, abs=1e-3) and np.all(np.diff(reach) < 0)
    rng = np.random.default_rng(12)
    tightest = np.inf
    for _ in range(400):
        q = rng.uniform(-math.pi, math.pi, 6)
        dq = rng.normal(0.0, rng.choice([0.01, 0.1, 1.0]), 6)
        sim.place(q)
        a = sim.human_clearance_m()
        sim.place(q + dq)
        b = sim.human_clearance_m()
        allowed = float(np.abs(dq) @ reach)
        assert abs(a - b) <= allowed
        tightest = min(tightest, allowed - abs(a - b))
    # each link's farthest point from each joint axis it turns, from pybullet's link frames
    for q in rng.uniform(-math.pi, math.pi, (100, 6)):
        sim.place(q)
        frames = [sim.link_pose(f"link{k + 1}") for k in range(6)]
        prop_position, prop_rotation = sim.link_pose("prop")
        corners = [
            prop_position + prop_rotation @ (np.array(SCENE.prop_offset) + np.array(c) * ur5.PROP_SIZE_M / 2)
            for c in np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).T.reshape(-1, 3)
        ]
        for k, (origin, rotation) in enumerate(frames):
            axis = rotation[:, 2]  # joint k+1 turns link k+1 about its frame's z
            for point in corners:
                offset = point - origin
                assert np.linalg.norm(offset - (offset @ axis) * axis) <= reach[k]


def test_clearance_certifier_decides_as_the_real_checks(sim: SimUR5) -> None:
    from services.executor.robot import ClearanceBound

    rng = np.random.default_rng(13)
    refused = certified = 0
    for _ in range(40):
        start = rng.uniform(-math.pi, math.pi, 6)
        poses = start + np.cumsum(rng.normal(0.0, 0.01, (200, 6)), axis=0)
        real = []
        for q in poses:
            sim.place(q)
            real.append(sim.human_clearance_m())
        threshold = float(np.quantile(real, rng.uniform(0.0, 0.3))) - rng.choice([0.0, 0.05, 0.2])
        certifier = ClearanceBound(sim)
        values = certifier.along(poses, threshold)
        failing = [k for k, c in enumerate(real) if c < threshold]
        assert len(values) == (failing[0] + 1 if failing else len(poses))
        assert np.all(values <= np.array(real[: len(values)]) + 1e-12)  # measured or a lower bound
        assert (values < threshold).tolist() == [c < threshold for c in real[: len(values)]]
        refused += bool(failing)
        certified += certifier.certified
    assert refused > 5 and certified > 1000


def test_the_driven_arm_needs_no_pybullet_until_asked(sim: SimUR5) -> None:
    driven = SimUR5(SCENE, HOME_Q)
    target = HOME_Q + 0.004
    driven.servoJ(list(target), time=0.008)
    assert not driven.has_world  # no world yet: nothing asked for geometry
    position, _ = driven.link_pose("flange")  # the world follows the arm when asked
    assert np.allclose(position, ur5.forward(driven.q)[:3, 3], atol=1e-6)
    driven.close()


def _rewrite_urdf(path: str, rounds: int) -> None:
    for _ in range(rounds):
        ur5.write_urdf(Path(path), SCENE.prop_offset)


def test_a_urdf_being_rewritten_by_another_process_is_never_read_half_written(tmp_path: Path) -> None:
    # evaluation workers are forked with one shared URDF directory and write the same file
    import multiprocessing
    import xml.etree.ElementTree as ET

    path = tmp_path / "ur5.urdf"
    ur5.write_urdf(path, SCENE.prop_offset)
    writer = multiprocessing.get_context("fork").Process(target=_rewrite_urdf, args=(str(path), 3000))
    writer.start()
    reads = 0
    try:
        while writer.is_alive() or reads == 0:
            ET.fromstring(path.read_text())  # a truncated or partial file does not parse
            reads += 1
    finally:
        writer.join(30)
    assert writer.exitcode == 0
    assert reads > 0
    assert [p.name for p in tmp_path.iterdir()] == ["ur5.urdf"], "a partial file was left behind"
