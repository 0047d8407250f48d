"""What a view shows: a run's recording as it was received, or a bare session as the pipeline
would take it (its frames through the services' cores in one process, ``inprocess.session_messages``)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

from schemas import keys
from schemas.messages import Message
from services.dataio.mcap_files import channel_topics, stream_messages
from services.evaluation.chain import ServiceArgs
from services.evaluation.inprocess import session_messages

Shown = tuple[Message, int | None]  # a message and when it was received (ns; None: made here)


def recorded(path: Path) -> Iterator[Shown]:
    """Every stream message of a recording, in arrival order, with its log time."""
    for m, message in stream_messages(path):
        yield message, m.log_time_ns


def has_robot(path: Path) -> bool:
    """Whether the file holds a run (robot states), not only a session's tracker streams."""
    suffix = keys.EXECUTOR_STATE.suffix
    return any(keys.parse_key(topic).suffix == suffix for topic in channel_topics(path))


def from_file(path: Path, args: ServiceArgs) -> Iterator[Shown]:
    """A run as recorded; a session through the cores (``args``: the services' flags)."""
    if has_robot(path):
        yield from recorded(path)
    else:
        for message in session_messages(path, args):
            yield message, None
