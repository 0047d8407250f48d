"""The ROS topics hapticflow writes, and the Zenoh keys zenoh-bridge-ros2dds routes them on;
nothing of ROS imported (the access-control rules read it too), and the type on each.

A topic is ``/hapticflow/<cell>/<name>`` (``topic``); its Zenoh key is the name without the leading
``/`` (``key_of``): zenoh-bridge-ros2dds maps a ROS name to a key that way (its
``ros2_name_to_key_expr``, with the bridge's default namespace ``/``; a bridge run with
``--namespace /x`` would look for ``x/hapticflow/...``). Every key is outside ``hri/**``.
"""

from __future__ import annotations

from typing import Final

from schemas.keys import STREAMS

ROOT: Final = "hapticflow"  # the first token of every topic (and so of every Zenoh key) this writes
JOINT_STATES: Final = "joint_states"
PROP_POSE: Final = "prop_pose"
SEGMENTS: Final = "segments"
MARKERS: Final = "markers"
RAW: Final = "raw"  # the recording's undecoded payloads (the export), one topic for all cells


def cell_token(cell: str) -> str:
    """``cell`` as one token of a ROS name: letters, digits and ``_``, not starting with a digit
    (ROS 2 design, "Topic and Service name mapping to DDS"; rmw_validate_full_topic_name). A ``-``
    becomes ``_``: ``cell-a`` and ``cell_a`` (``7`` and ``cell_7``) share topics, and a cell list
    holding both is refused (``services.tools.acl.served_cells``: each one's ros2 identity would
    be granted the other's keys)."""
    token = cell.replace("-", "_")
    return f"cell_{token}" if token[:1].isdigit() else token


def topic(cell: str, name: str, root: str = ROOT) -> str:
    """The ROS topic of ``name`` (``joint_states``, ``tracker/frame``) for ``cell``."""
    return f"/{root}/{cell_token(cell)}/{name}"


def key_of(ros_topic: str) -> str:
    """The Zenoh key zenoh-bridge-ros2dds routes a topic on: its name without the leading ``/``
    (the bridge's ``ros2_name_to_key_expr``, with its default namespace ``/``)."""
    return ros_topic.removeprefix("/")


STANDARD_TYPES: Final = {  # ROS 2's own message types, by topic name
    JOINT_STATES: "sensor_msgs/msg/JointState",
    PROP_POSE: "geometry_msgs/msg/PoseStamped",
    SEGMENTS: "trajectory_msgs/msg/JointTrajectory",
    MARKERS: "visualization_msgs/msg/MarkerArray",
}


def type_of(name: str) -> str | None:
    """The ROS type on the topic ``name`` (after ``/hapticflow/<cell>/``): a standard one, or a
    stream's own as hapticflow_msgs (``tracker/frame`` → ``hapticflow_msgs/msg/TrackerFrame``)."""
    if name in STANDARD_TYPES:
        return STANDARD_TYPES[name]
    model = next((s.model for s in STREAMS if s.suffix == name), None)
    return None if model is None else f"hapticflow_msgs/msg/{model.__name__}"
