"""The ros2 adapter's core: hapticflow's messages in, (Zenoh key, CDR) out.

Pure: the mapping is ``schemas.ros2.convert`` (the rosbag2 export's too); this adds the keys
zenoh-bridge-ros2dds routes each topic on and counts what could not be sent.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

from schemas.messages import Message
from schemas.ros2.convert import UNREPRESENTABLE, RosMapping
from schemas.ros2.topics import cell_token, key_of


@dataclass(frozen=True)
class RosOut:
    key: str  # the Zenoh key (the ROS topic without its leading /)
    name: str  # the topic after /hapticflow/<cell>/ (joint_states, tracker/frame ...): what is counted
    cdr: bytes  # the serialized message, CDR little endian with its encapsulation header


def published_ns(pub_wall: float | None, recv_wall: float) -> int:
    """A header stamp: the wall time the message was published (its attachment's), else when it
    came (a publisher that sent no attachment). A time whose ns are past a float's range (1e300 s)
    is ``round``'s ``OverflowError``, not a number its ``ValueError``: ``Ros2Out.received`` counts them."""
    return round((pub_wall if pub_wall is not None else recv_wall) * 1e9)


class Ros2Out:
    def __init__(self, mapping: RosMapping) -> None:
        self.mapping = mapping
        self.skipped: Counter[str] = Counter()  # by reason: a standard message not made, or not serialized

    def received(self, message: Message, pub_wall: float | None, recv_wall: float) -> list[RosOut]:
        """``messages`` of a message as it came: stamped ``published_ns``, a wall time no stamp
        holds counted ``unrepresentable`` as a value no field holds is, not raised."""
        try:
            stamp_ns = published_ns(pub_wall, recv_wall)
        except UNREPRESENTABLE:
            self.skipped["unrepresentable"] += 1
            return []
        return self.messages(message, stamp_ns)

    def messages(self, message: Message, stamp_ns: int) -> list[RosOut]:
        try:
            converted = self.mapping.convert(message, stamp_ns)
        except UNREPRESENTABLE:
            self.skipped["unrepresentable"] += 1
            return []
        self.skipped.update(converted.skipped)
        prefix = f"/{self.mapping.root}/{cell_token(message.cell)}/"
        out: list[RosOut] = []
        for ros in converted.messages:
            try:
                cdr = ros.cdr()
            except UNREPRESENTABLE:
                self.skipped["unrepresentable"] += 1
                continue
            out.append(RosOut(key_of(ros.topic), ros.topic.removeprefix(prefix), cdr))
        return out
