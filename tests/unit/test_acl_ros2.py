"""The ros2 adapter's and the ROS 2 bridge's identities in the generated access control: what each
may do, judged key by key as the router would (an allow rule whose key expression includes the
key; default deny)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import zenoh
from typer.testing import CliRunner

from schemas import keys
from schemas.ros2 import topics
from services.cli import app
from services.tools import acl

pytestmark = pytest.mark.unit


def allowed(control: dict[str, Any], user: str, flow: str, message: str, key: str) -> bool:
    rules = {r["id"]: r for r in control["rules"]}
    (policy,) = [p for p in control["policies"] if p["subjects"] == [user]]
    return any(
        flow in rules[r]["flows"]
        and message in rules[r]["messages"]
        and any(zenoh.KeyExpr(k).includes(zenoh.KeyExpr(key)) for k in rules[r]["key_exprs"])
        for r in policy["rules"]
    )


FORMS = ("hri/{cell}/{suffix}", "hri/*/{suffix}", "hri/{cell}/**", "hri/**", "**")


@pytest.mark.parametrize("cells", [None, ["cell0", "cell-b"]])
def test_the_ros2_identity_reads_every_stream_and_publishes_on_its_ros_keys_only(
    cells: list[str] | None,
) -> None:
    control = acl.access_control(cells)
    for cell in cells or ["cell0"]:
        user = acl.identity("ros2", cell if cells else acl.ALL_CELLS)
        token = "cell_b" if cell == "cell-b" else cell
        for stream in keys.STREAMS:
            assert allowed(control, user, "ingress", "declare_subscriber", stream.key(cell)), stream
            assert allowed(control, user, "egress", "put", stream.key(cell)), stream
            for form in FORMS:  # it can put on no stream, in no form of key
                key = form.format(cell=cell, suffix=stream.suffix)
                assert not allowed(control, user, "ingress", "put", key), key
        for name in ("joint_states", "markers", "tracker/frame"):
            assert allowed(control, user, "ingress", "put", f"hapticflow/{token}/{name}")
        assert not allowed(control, user, "ingress", "put", "hapticflow/**")
        assert allowed(control, user, "ingress", "liveliness_token", keys.liveliness(cell, "ros2"))
        assert not allowed(control, user, "ingress", "liveliness_token", keys.liveliness(cell, "executor"))
        assert allowed(control, user, "ingress", "declare_queryable", keys.status_key(cell, "ros2"))
        assert not allowed(control, user, "ingress", "declare_queryable", keys.status_key(cell, "executor"))
    if cells:  # one cell's adapter: not another's ROS keys, not another's streams
        assert not allowed(control, "ros2@cell0", "ingress", "put", "hapticflow/cell_b/joint_states")
        assert not allowed(
            control, "ros2@cell0", "ingress", "declare_subscriber", keys.TRACKER_FRAME.key("cell-b")
        )


def test_the_ros2_bridge_receives_the_ros_keys_and_nothing_else() -> None:
    control = acl.access_control(["cell0"])
    user = acl.ROS2_BRIDGE
    assert user in acl.identities(["cell0"])
    for key in ("hapticflow/cell0/joint_states", "hapticflow/other/markers"):
        assert allowed(control, user, "ingress", "declare_subscriber", key)
        assert allowed(control, user, "egress", "put", key)
        assert not allowed(control, user, "ingress", "put", key)
    for stream in keys.STREAMS:
        for message, flow in (("declare_subscriber", "ingress"), ("put", "egress"), ("put", "ingress")):
            assert not allowed(control, user, flow, message, stream.key("cell0")), (stream, message)
    assert not allowed(control, user, "ingress", "liveliness_token", keys.liveliness("cell0", "ros2"))
    assert not allowed(control, user, "ingress", "query", keys.status_key("cell0", "ros2"))


@pytest.mark.parametrize(("a", "b"), [("cell-a", "cell_a"), ("7", "cell_7")])
def test_cells_with_one_ros_name_are_refused_before_any_identity_is_made(
    a: str, b: str, tmp_path: Path
) -> None:
    """``ros2@cell-a`` would be granted puts on ``cell_a``'s ROS keys (both are ``cell_a`` in a ROS
    name): the access control, the identities and the credentials refuse the list, in one line."""
    from services.tools.credentials import Layout, write_credentials

    assert topics.cell_token(a) == topics.cell_token(b)
    said = rf"cells '{a}' and '{b}' share the ROS name '{topics.cell_token(b)}'"
    for make in (acl.access_control, acl.identities):
        with pytest.raises(ValueError, match=said):
            make(["cell0", a, b])
    with pytest.raises(ValueError, match=said):
        write_credentials(tmp_path / "secrets", Layout(), ["cell0", a, b])
    assert not (tmp_path / "secrets").exists()  # nothing written
    result = CliRunner().invoke(app, ["secure", "acl", "--cells", f"cell0,{a},{b}"])
    assert result.exit_code == 2 and "Invalid value for --cells" in result.output
    assert "share the ROS name" in " ".join(result.output.replace("│", " ").split())
    assert acl.identity("ros2", a) in acl.identities(["cell0", a])  # either alone is a cell
