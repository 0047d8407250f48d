"""A recording as a rosbag2 bag (``hapticflow export --rosbag2 OUT``): what ``ros2 bag play``,
``ros2 bag info``, Foxglove and rosbags read, the lab's ROS 2 tools on a run.

The bag is a folder: ``metadata.yaml`` and one MCAP file (rosbag2 storage ``mcap``, metadata
version 8: the older of the two rosbags writes, which Humble's and Jazzy's ``ros2 bag`` both read),
every message in CDR (serialization format ``cdr``) with its message definition. The messages are
the ros2 adapter's (``schemas/ros2/convert.py``, the same mapping): the standard topics
(``joint_states``, ``prop_pose``, ``segments`` with a library, ``markers``) and every recorded
stream message as its ``hapticflow_msgs`` type on its stream's topic (``/hapticflow/<cell>/tracker/frame``
…); payloads the recorder kept raw on ``/hapticflow/raw`` (``hapticflow_msgs/msg/RawPayload``).
Each message's bag timestamp is its recorded log time, ns (when the recorder received it, as
``ros2 bag record`` stamps); its header stamp, its publication wall time (the recording's publish
time). The recording's metadata records are the bag's ``custom_data`` (``hapticflow.<name>.<key>``).

Read and written in one pass; what is valid is written and what is not is said. A recording cut
short (a recorder killed, a copy in progress): the messages before the cut are written and
``on_cut`` is told where it is (the result's ``cut``). A stored message that does not decode (a
damaged or hostile file) is left out and counted (``skipped["undecodable"]``, the first one's
position and reason in ``undecodable``), and the rest is written. A file that is not MCAP is a
``BadFile`` and leaves no bag; a recording with no message that decodes writes nothing, not even
``out``. ``default_library``: the library a recording's segments are drawn from when none is given
(its robot's speed profile's, as ``hapticflow library`` links it).
"""

from __future__ import annotations

import shutil
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Final

from rosbags.interfaces import Connection
from rosbags.rosbag2 import StoragePlugin, Writer

from schemas.keys import parse_key
from schemas.messages import Message, RobotState
from schemas.ros2.convert import UNREPRESENTABLE, RosMapping, RosMessage
from schemas.ros2.typestore import STORE, TYPESTORE
from schemas.scene import DEFAULT_SCENE, load_scene
from services.dataio.errors import BadFile, Truncated, keep_what_was_read
from services.dataio.mcap_files import channel_topics, decode_recorded, read_messages, read_metadata
from services.dataio.mcap_records import OnCut
from services.dataio.trajectories import DEFAULT_LIBRARY_DIR, library_for, load_segment_paths
from services.safety.profiles import DEFAULT_PROFILE

BAG_VERSION: Final = 8
STORAGE: Final = StoragePlugin.MCAP


@dataclass
class Rosbag2Export:
    """What was written: the bag (None: nothing), per topic its type and messages, the recorded
    messages read, what had no ROS form (by reason), the first stored message that did not decode
    (each is ``skipped["undecodable"]``) and where the recording was cut, if it was."""

    bag: Path | None
    topics: dict[str, tuple[str, int]] = field(default_factory=dict)
    read: int = 0
    skipped: Counter[str] = field(default_factory=Counter)
    cut: Truncated | None = None
    undecodable: BadFile | None = None

    @property
    def messages(self) -> int:
        return sum(n for _, n in self.topics.values())

    def lines(self) -> list[str]:
        """What ``hapticflow export --rosbag2`` prints: a line per topic, then the bag's, then
        the undecodable messages' (how many, the first one's position and reason)."""
        out = [f"{name}: {n} {msgtype}" for name, (msgtype, n) in sorted(self.topics.items())]
        if self.bag is None:
            held = "no message that decodes" if self.undecodable is not None else "no message"
            out.append(f"nothing written: the recording holds {held} ({self.read} read)")
            return out + self._undecodable_line()
        line = (
            f"{self.bag}: rosbag2 ({STORAGE.name.lower()}, version {BAG_VERSION}, {STORE.value} types,"
            f" metadata.yaml), {self.messages} messages on {len(self.topics)} topics"
            f" from {self.read} recorded"
        )
        if self.skipped:
            line += "; not in the bag: " + ", ".join(f"{r} {n}" for r, n in sorted(self.skipped.items()))
        out.append(line)
        return out + self._undecodable_line()

    def _undecodable_line(self) -> list[str]:
        bad = self.undecodable
        if bad is None:
            return []
        n = self.skipped["undecodable"]
        return [
            f"not written: {n} undecodable message{'s' * (n != 1)}, the first {bad.position}: {bad.reason}"
        ]


class _Bag:
    """The bag, opened with its first message."""

    def __init__(self, out: Path, custom_data: dict[str, str]) -> None:
        self.out = out
        self.custom_data = custom_data
        self.writer: Writer | None = None
        self.connections: dict[tuple[str, str], Connection] = {}

    def write(self, ros: RosMessage, data: bytes, timestamp_ns: int) -> None:
        if self.writer is None:
            self.writer = Writer(self.out, version=BAG_VERSION, storage_plugin=STORAGE)
            for key, value in self.custom_data.items():
                self.writer.set_custom_data(key, value)
            self.writer.open()
        connection = self.connections.get((ros.topic, ros.msgtype))
        if connection is None:
            connection = self.writer.add_connection(ros.topic, ros.msgtype, typestore=TYPESTORE)
            self.connections[(ros.topic, ros.msgtype)] = connection
        self.writer.write(connection, timestamp_ns, data)

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()

    def abort(self) -> None:
        if self.writer is not None:
            self.writer.abort()
            shutil.rmtree(self.out, ignore_errors=True)


def _custom_data(recording: Path) -> dict[str, str]:
    data = {"hapticflow.recording": recording.name, "hapticflow.header_stamp": "publication wall time"}
    try:
        metadata = read_metadata(recording)
    except BadFile:  # cut short (its summary is at the end) or not MCAP: reading the messages says
        return data
    for name, values in metadata.items():
        data.update({f"hapticflow.{name}.{key}": value for key, value in values.items()})
    return data


def export_rosbag2(
    recording: Path | str,
    out: Path,
    *,
    scene: Path = DEFAULT_SCENE,
    library: Path | None = None,
    on_cut: OnCut = keep_what_was_read,
) -> Rosbag2Export:
    """``recording`` as a rosbag2 bag in the new folder ``out`` (one that exists is refused:
    ``FileExistsError``). ``scene``: the target points' positions and the base frame; ``library``:
    the executor's trajectory library, for ``segments`` (none: no segment trajectories, counted)."""
    recording = Path(recording)
    refuse_existing(out)
    paths = load_segment_paths(library) if library is not None else None
    mapping = RosMapping(load_scene(scene), paths.joint_path if paths is not None else None)
    result = Rosbag2Export(bag=None)

    def cut(stop: Truncated) -> None:
        result.cut = stop
        on_cut(stop)

    def undecodable(bad: BadFile) -> None:  # counted, the first kept; the export goes on
        result.skipped["undecodable"] += 1
        if result.undecodable is None:
            result.undecodable = bad

    def unread(bad: BadFile) -> None:  # one read_messages could not decode: read, and left out
        result.read += 1
        undecodable(bad)

    bag = _Bag(out, _custom_data(recording))
    try:
        for m in read_messages(recording, raw=True, on_cut=cut, on_bad=unread):
            result.read += 1
            if m.raw:
                converted: tuple[RosMessage, ...] = (mapping.raw(m.topic, m.payload, m.log_time_ns),)
            else:
                model = parse_key(m.topic).model
                if model is None or not issubclass(model, Message):
                    result.skipped["not_a_stream"] += 1
                    continue
                try:
                    message = decode_recorded(recording, m, model)
                except BadFile as bad:
                    undecodable(bad)
                    continue
                try:
                    made = mapping.convert(message, m.publish_time_ns)
                except UNREPRESENTABLE:
                    result.skipped["unrepresentable"] += 1
                    continue
                result.skipped.update(made.skipped)
                converted = made.messages
            for ros in converted:
                try:
                    data = ros.cdr()
                except UNREPRESENTABLE:
                    result.skipped["unrepresentable"] += 1
                    continue
                bag.write(ros, data, m.log_time_ns)
                msgtype, n = result.topics.get(ros.topic, (ros.msgtype, 0))
                result.topics[ros.topic] = (msgtype, n + 1)
    except BaseException:
        bag.abort()
        raise
    bag.close()
    result.bag = out if bag.writer is not None else None
    return result


def refuse_existing(out: Path) -> None:
    """A bag is written into a new folder: one that exists is a ``FileExistsError``."""
    if out.exists():
        raise FileExistsError(f"{out} exists already: a bag is written into a new folder")


def recorded_speed_profile(recording: Path | str) -> str | None:
    """The speed profile the recording's robot kept: its first robot state's ``speed_profile``
    (None: no robot state, one of before the field, or a file that does not read: the export says)."""
    try:
        states = tuple(t for t in channel_topics(recording) if parse_key(t).model is RobotState)
        for m in read_messages(recording, states, on_bad=lambda bad: None) if states else ():
            try:
                return decode_recorded(recording, m, RobotState).speed_profile
            except BadFile:  # an undecodable one: the next
                continue
    except BadFile:
        pass
    return None


def default_library(recording: Path | str, folder: Path | None = None) -> tuple[Path | None, str]:
    """The library for ``recording``'s segments when none is given, and a line saying which: its
    robot's speed profile's link in ``folder`` (default ``DEFAULT_LIBRARY_DIR``, run/cache: where
    ``hapticflow library --speed-profile NAME`` links it); for a recording that names no profile,
    the paper profile's (the executor's default); else none (its segments are counted, not drawn:
    another profile's library would give them the wrong timing)."""
    folder = folder if folder is not None else DEFAULT_LIBRARY_DIR
    profile = recorded_speed_profile(recording)
    named = library_for(profile, folder) if profile is not None else None
    paper = library_for(DEFAULT_PROFILE, folder)
    if named is not None and named.is_file():
        return named, f"segments from {named} (the recording's speed profile, {profile})"
    own = "the recording names no speed profile" if profile is None else f"none for its profile {profile!r}"
    if profile is None and paper is not None and paper.is_file():
        return paper, f"segments from {paper}, the {DEFAULT_PROFILE} profile's ({own})"
    looked = named if profile is not None else paper
    return None, (
        f"no segment trajectories ({own}; no {looked}: `hapticflow library --speed-profile NAME`"
        " links one, or give --library)"
    )
