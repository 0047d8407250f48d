from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from schemas import keys
from schemas.messages import ServiceStatus, TrackerFrame
from schemas.scene import DEFAULT_SCENE, Scene, load_scene
from tests.conftest import SHARED_DATA

pytestmark = pytest.mark.unit


def test_stream_keys_follow_the_layout() -> None:
    assert keys.TRACKER_FRAME.key("cell0") == "hri/cell0/tracker/frame"
    assert keys.PREDICTOR_HAND.key("*") == "hri/*/predictor/hand"
    assert keys.liveliness("cell0", "predictor") == "hri/cell0/alive/predictor"
    assert keys.status_key("cell0", "selector") == "hri/cell0/selector/status"


def test_parse_key_names_the_model() -> None:
    for stream in keys.STREAMS:
        parsed = keys.parse_key(stream.key("c7"))
        assert parsed.cell == "c7" and parsed.model is stream.model
    assert keys.parse_key("hri/c/tracker/frame").model is TrackerFrame
    assert keys.parse_key("hri/c/predictor/status").model is ServiceStatus
    assert keys.parse_key("hri/c/nothing/here").model is None
    assert keys.parse_key("other/key").model is None


def test_bundled_scene_is_the_papers() -> None:
    scene = load_scene()
    assert [p.id for p in scene.interaction] == list(range(1, 19))
    assert [p.id for p in scene.safe] == list(range(20, 25))
    for p in scene.safe:  # safe points lie on the partition plane
        assert abs(scene.partition.signed_distance(p.position)) < 0.01
    # the person's side: the long-range interior points are beyond the plane from the robot
    for pid in (1, 2, 3, 12, 17, 18):
        assert scene.partition.signed_distance(scene.point(pid).position) < 0
    assert scene.partition.signed_distance(scene.robot.position) > 0
    assert scene.partition.signed_distance(scene.human.centre) < 0
    assert min(scene.human_distance(p.position) for p in scene.interaction) > 0.15


def _scene_data() -> dict:
    with open(DEFAULT_SCENE, "rb") as f:
        return tomllib.load(f)


def test_scene_rejects_safe_point_off_plane() -> None:
    data = _scene_data()
    safe = next(p for p in data["points"] if p["kind"] == "safe")
    safe["position"][2] += 0.0
    safe["position"][0] += 0.2
    with pytest.raises(ValueError, match="safe point 20"):
        Scene.model_validate(data)


def test_scene_rejects_point_inside_human() -> None:
    data = _scene_data()
    data["human"]["radius"] = 0.6
    with pytest.raises(ValueError, match="inside the human sphere"):
        Scene.model_validate(data)


def test_scene_rejects_duplicate_ids() -> None:
    data = _scene_data()
    data["points"].append(dict(data["points"][0]))
    with pytest.raises(ValueError, match="duplicate point ids"):
        Scene.model_validate(data)


def test_exported_json_schemas_are_current(tmp_path: Path) -> None:
    from schemas.export import export_json_schemas

    committed = Path(__file__).resolve().parents[2] / "schemas" / "jsonschema"
    for path in export_json_schemas(tmp_path):
        assert path.read_text() == (committed / path.name).read_text(), (
            f"run `make schemas`: {path.name} is stale"
        )


# the authors' points the bundled scene was built from; they live in the workspace's shared data
# beside the repository, which holds no copy of them (deploy/scene/lobbybot.toml is what they became)
SCENE_CSV = SHARED_DATA / "scene" / "lobbybot_points.csv"


def test_scene_file_is_the_authors_csv() -> None:
    import csv

    if not SCENE_CSV.exists():
        pytest.skip(
            f"{SCENE_CSV} is missing (the workspace's shared data, outside the repository):"
            " deploy/scene/lobbybot.toml is not checked against the authors' points"
        )
    scene = load_scene()
    assert SCENE_CSV.as_posix().endswith("/" + scene.source)  # the file the TOML says it came from
    rows = list(csv.DictReader(SCENE_CSV.open()))
    assert len(rows) == len(scene.points)
    for row in rows:
        p = scene.point(int(row["id"]))
        assert p.kind == row["kind"]
        assert p.position == pytest.approx(
            (float(row["robot_x"]), float(row["robot_y"]), float(row["robot_z"]))
        )
    assert scene.partition.normal == pytest.approx((0.707, 0.707, 0.0), abs=1e-3)
    assert scene.partition.offset == pytest.approx(-0.346)
