"""The UR5 model: URDF forward kinematics against the DH chain, exact IK, every point presented,
the ur_rtde-shaped simulation's limits."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from schemas.scene import load_scene
from services.executor import ur5
from services.executor.robot import HOME_Q, SimUR5, point_configurations

pytestmark = pytest.mark.unit
SCENE = load_scene()
RNG = np.random.default_rng(3)


@pytest.fixture(scope="module")
def sim() -> SimUR5:
    robot = SimUR5(SCENE)
    yield robot  # type: ignore[misc]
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
