"""The cell as a 3D scene: what each message draws, and the arm's frames chained to its flange
(each drawn message read back through its protobuf schema, as Foxglove reads it)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from schemas.messages import HandPrediction, RobotState, TargetDecision, TrackerFrame
from schemas.scene import load_scene
from services.kinematics import ur5
from services.recorder.scene import TRAIL, Scene3D, SceneWriter
from tests.mcap_check import protobuf_reader

pytestmark = pytest.mark.unit
SCENE = load_scene()
HEADER: dict[str, Any] = {"cell": "c", "seq": 0, "stamp": 1.0, "frame_seq": 0}
WALLS: dict[str, Any] = {"frame_wall": 1.0, "recv_wall": 1.0, "pub_wall": 1.0}


def read(message: Scene3D) -> Any:
    schema = message.get_schema()
    return protobuf_reader(schema.name, schema.data)(message.encode())


def drawn(writer: SceneWriter, message: Any, ns: int) -> dict[str, Any]:
    return {topic: read(m) for topic, m in writer.messages(message, ns)}


def frame(k: int) -> TrackerFrame:
    fields = {**HEADER, "seq": k, "frame_seq": k, "session": "s", "trial": 0, "hand": (0.1 * k, 0.0, 0.2)}
    return TrackerFrame.model_validate(fields)


def test_a_cells_first_message_draws_the_static_scene_once() -> None:
    writer = SceneWriter(SCENE)
    first = drawn(writer, frame(0), 10)
    assert list(first) == ["scene/c/static", "scene/c/hand"]
    entities = {e.id: e for e in first["scene/c/static"].entities}
    assert set(entities) == {"points", "partition_plane", "human"}
    assert len(entities["points"].spheres) == len(SCENE.points)
    assert entities["human"].spheres[0].size.x == pytest.approx(2 * SCENE.human.radius)
    assert list(drawn(writer, frame(1), 20)) == ["scene/c/hand"]  # not again
    writer.forget("c")
    assert next(iter(drawn(writer, frame(2), 30))) == "scene/c/static"  # a new cell: again


def test_the_hand_trail_keeps_the_last_second() -> None:
    writer = SceneWriter(SCENE)
    for k in range(TRAIL + 10):
        last = drawn(writer, frame(k), k)
    (hand,) = last["scene/c/hand"].entities
    assert len(hand.lines[0].points) == TRAIL
    assert hand.lines[0].points[-1].x == pytest.approx(0.1 * (TRAIL + 9))
    assert hand.spheres[0].pose.position.x == pytest.approx(0.1 * (TRAIL + 9))


def test_the_prediction_is_drawn_with_its_2_sigma_ellipsoid_and_an_invalid_one_not_at_all() -> None:
    writer = SceneWriter(SCENE)
    writer.messages(frame(0), 0)
    fields = {**HEADER, **WALLS, "model": "cv", "mean": (0.3, 0.1, 0.2), "variance": (0.01, 0.04, 0.0),
              "window_s": 2.0, "horizon_s": 0.3, "fit_ms": 0.1}  # fmt: skip
    got = drawn(writer, HandPrediction.model_validate({**fields, "valid": True}), 5)
    ellipsoid = got["scene/c/prediction"].entities[0].spheres[1].size
    assert (ellipsoid.x, ellipsoid.y, ellipsoid.z) == pytest.approx((0.4, 0.8, 0.0))  # 2σ each way
    assert writer.messages(HandPrediction.model_validate({**fields, "valid": False}), 6) == []


def test_the_target_is_coloured_by_its_kind() -> None:
    writer = SceneWriter(SCENE)
    writer.messages(frame(0), 0)
    colours = {}
    safe = next(p for p in SCENE.points if p.kind == "safe")
    interaction = next(p for p in SCENE.points if p.kind != "safe")
    for p in (safe, interaction):
        decision = TargetDecision.model_validate(
            {
                **HEADER,
                **WALLS,
                "strategy": "STD",
                "point": p.id,
                "kind": p.kind,
                "rule": "nn",
                "hand_used": (0, 0, 0),
            }
        )
        marker = drawn(writer, decision, 1)["scene/c/target"].entities[0].spheres[0]
        assert (marker.pose.position.x, marker.pose.position.y) == pytest.approx(p.position[:2])
        colours[p.kind] = (marker.color.r, marker.color.g)
    assert colours["safe"] != colours["interaction"]


def test_the_arms_frames_chain_to_the_flange_of_its_forward_kinematics() -> None:
    writer = SceneWriter(SCENE)
    writer.messages(frame(0), 0)
    q = (0.3, -1.2, 1.1, -0.4, 1.3, 0.2)
    state = RobotState.model_validate(
        {**HEADER, **WALLS, "executor": "ur5", "joints": q, "tcp_position": (0.1, 0.2, 0.3),
         "tcp_orientation": (0.0, 0.0, 0.0, 1.0), "prop_position": (0.1, 0.2, 0.4), "moving": False,
         "human_distance_m": 0.5}
    )  # fmt: skip
    transforms = drawn(writer, state, 7)["scene/c/tf"].transforms
    chain, names = np.eye(4), []
    for t in transforms:
        names.append((t.parent_frame_id, t.child_frame_id))
        if t.child_frame_id == "prop":
            assert (t.translation.x, t.translation.y, t.translation.z) == pytest.approx((0.1, 0.2, 0.4))
            continue
        step = np.eye(4)
        step[:3, :3] = Rotation.from_quat(
            [t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w]
        ).as_matrix()
        step[:3, 3] = [t.translation.x, t.translation.y, t.translation.z]
        chain = chain @ step
    assert names[0] == ("world", "base") and names[-2] == ("link5", "link6")
    assert names[-1] == ("world", "prop")
    base = np.eye(4)
    base[:3, :3] = Rotation.from_euler("z", SCENE.robot.yaw_rad).as_matrix()
    base[:3, 3] = SCENE.robot.position
    np.testing.assert_allclose(chain, base @ ur5.forward(q), atol=1e-9)
