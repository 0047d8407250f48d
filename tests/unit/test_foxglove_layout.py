"""The Foxglove layout in deploy/ is the one the layout API makes, on the streams the recorder writes."""

import json

import pytest

from schemas import keys
from services.stack import REPO
from services.tools.foxglove_layout import layout

pytestmark = pytest.mark.unit


def test_the_committed_layout_is_the_one_the_sdk_makes() -> None:
    committed = json.loads((REPO / "deploy" / "foxglove" / "hapticflow.json").read_text())
    assert committed == json.loads(layout("cell0").to_json())


def test_the_layout_opens_the_3d_panel_in_world_and_plots_recorded_streams() -> None:
    made = json.loads(layout("cellX").to_json())
    panels: list[dict] = []

    def walk(node: dict) -> None:
        if node.get("type") == "panel":
            panels.append(node)
        for item in node.get("items", []):
            walk(item["content"])

    walk(made["content"])
    kinds = [p["panelType"] for p in panels]
    assert kinds.count("ThreeDee") == 1 and kinds.count("Plot") == 3
    assert next(p for p in panels if p["panelType"] == "ThreeDee")["config"]["fixedFrame"] == "world"
    topics = {
        path["value"].split(".")[0]
        for p in panels
        if p["panelType"] == "Plot"
        for path in p["config"]["paths"]
    }
    streams = {
        s.key("cellX")
        for s in (keys.EXECUTOR_STATE, keys.SELECTOR_TARGET, keys.TRACKER_FRAME, keys.PREDICTOR_HAND)
    }
    assert topics == streams
