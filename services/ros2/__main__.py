"""ROS 2 out (``hapticflow serve ros2``): the cell's robot, hand and decisions as ROS 2 messages,
in CDR on the Zenoh keys zenoh-bridge-ros2dds routes to a lab's ROS 2 graph. Off by default:
``supervisorctl start ros2`` under ``make up``.

What it publishes (``schemas/ros2/convert.py``), per cell, topic ``/hapticflow/<cell>/<name>`` on
key ``hapticflow/<cell>/<name>``: ``joint_states`` (sensor_msgs/msg/JointState), ``prop_pose``
(geometry_msgs/msg/PoseStamped), ``segments`` (trajectory_msgs/msg/JointTrajectory, with the
executor's library: ``library``), ``markers`` (visualization_msgs/msg/MarkerArray) and, with
``custom_types``, each stream as hapticflow_msgs (``tracker/frame`` ... ``recorder/trial``).

Why zenoh-bridge-ros2dds and not rmw_zenoh's own keys: the bridge works whatever RMW the lab's
nodes use (it speaks DDS to them: Fast DDS, Cyclone DDS) and is one process on the ROS side; its
key for a topic is the topic's name, its payload the CDR bytes as DDS carries them (it writes them
with ``dds_writecdr``). rmw_zenoh's keys (``<domain>/<topic>/<type>/<RIHS01 hash>``) would need
the type hashes, a publisher GID, the attachment rmw_zenoh reads (sequence number, source
timestamp, GID) and graph liveliness tokens per node and publisher, and work with rmw_zenoh only.
The bridge creates the Zenoh→DDS route for a topic when it discovers a DDS reader of it (a
``ros2 topic echo``, RViz): a topic nobody on the ROS side reads costs nothing past the router.

On the lab's ROS 2 side (ROS 2 Humble or Jazzy, any DDS RMW):

    zenoh-bridge-ros2dds -c deploy/ros2/zenoh-bridge-ros2dds.json5 -e tcp/<router-host>:7447
    ros2 topic echo /hapticflow/cell0/joint_states sensor_msgs/msg/JointState
    rviz2   # Fixed Frame: base; add JointState-driven RobotModel, MarkerArray /hapticflow/cell0/markers,
            # Pose /hapticflow/cell0/prop_pose

(deploy/ros2/README.md has the secure profile's, the UR description's and hapticflow_msgs' steps.)
Bad input never stops it: an undecodable or refused message is counted by the node, a value a ROS
field cannot hold, or a message that has no ROS form (no joints, a segment not in the library),
is counted per reason in the status's ``skipped_<reason>``.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence

from schemas import keys
from schemas.messages import Message
from schemas.ros2.convert import RosMapping
from schemas.ros2.topics import cell_token
from schemas.scene import load_scene
from services.dataio.trajectories import load_segment_paths
from services.ros2.core import Ros2Out
from services.ros2.settings import Ros2Settings
from services.runtime import Node, Received
from services.runtime.node import RawPublisher
from services.runtime.service import serve

STREAMS = (  # what it reads: every stream (the custom types carry each), the standard types five
    keys.TRACKER_FRAME, keys.TRACKER_TRIAL, keys.PREDICTOR_HAND, keys.SELECTOR_TARGET,
    keys.EXECUTOR_STATE, keys.EXECUTOR_EVENT, keys.RECORDER_TRIAL,
)  # fmt: skip


def build(node: Node, settings: Ros2Settings) -> Callable[[], None] | None:
    scene = load_scene(settings.scene)
    library = settings.library
    paths = load_segment_paths(library) if library is not None and library.exists() else None
    if paths is None:
        node.log.warning(
            "no trajectory library (%s; `hapticflow library --speed-profile NAME` makes"
            " run/cache/trajectories-NAME.npz, the executor's): segment trajectories are not published",
            f"{library} does not exist" if library is not None else "library not set",
        )
    else:
        node.log.info("trajectory library %s: %d segments", paths.path, len(paths.segments))
    core = Ros2Out(RosMapping(scene, paths.joint_path if paths else None, custom=settings.custom_types))
    publishers: dict[str, dict[str, RawPublisher]] = {}  # cell → key → its publisher

    def publish(message: Message, received: Received) -> None:
        by_key = publishers.setdefault(message.cell, {})
        for out in core.received(message, received.pub_wall, received.recv_wall):
            pub = by_key.get(out.key)
            if pub is None:
                pub = by_key[out.key] = node.raw_publisher(out.key, f"ros2/{out.name}")
            pub.put(out.cdr)

    def forget(cell: str) -> None:
        for pub in publishers.pop(cell, {}).values():
            pub.undeclare()

    node.status_extra = lambda: {
        "library_segments": len(paths.segments) if paths is not None else 0,
        "custom_types": int(settings.custom_types),
        **{f"skipped_{reason}": n for reason, n in sorted(core.skipped.items())},
    }
    for stream in STREAMS:
        node.subscribe(stream, publish)
    node.on_cell_expired(forget)
    if settings.cell != "*":
        node.log.info("publishing under /%s/%s/ (ROS topics)", core.mapping.root, cell_token(settings.cell))
    return None


def main(argv: Sequence[str] | None = None) -> None:
    serve("ros2", Ros2Settings, build, argv)


if __name__ == "__main__":
    main(sys.argv[1:])
