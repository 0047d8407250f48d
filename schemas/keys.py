"""Key expressions of hapticflow, defined once, each next to the model it carries.

Layout: ``hri/<cell>/<stage>/<stream>``; liveliness ``hri/<cell>/alive/<service>``; queryables
``hri/<cell>/<service>/config`` and ``hri/<cell>/<service>/status``. A cell may be ``*`` in a
subscription to serve many cells from one process.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Final, Generic, TypeVar

from pydantic import BaseModel

from schemas.messages import (
    ExecutorEvent,
    HandPrediction,
    Message,
    Reply,
    RobotState,
    ServiceConfig,
    ServiceStatus,
    TargetDecision,
    TrackerFrame,
    TrialInfo,
    TrialSummary,
)

ROOT = "hri"
DEFAULT_CELL = "cell0"
SERVICES = ("tracker_bridge", "predictor", "selector", "executor", "recorder", "ros2")

M_co = TypeVar("M_co", bound=Message, covariant=True)


@dataclass(frozen=True)
class Stream(Generic[M_co]):
    """One published stream: ``hri/<cell>/<stage>/<name>`` carrying ``model``.

    Typed by its model: ``Node.subscribe(TRACKER_FRAME, handler)`` takes a handler of
    ``TrackerFrame`` and ``Node.publisher(TRACKER_FRAME)`` is a ``Publisher[TrackerFrame]``.
    Covariant (a stream of frames is a stream of messages, ``Stream[Message]`` any stream), so a
    publisher of a stream widened so is a ``Publisher[Message]``: name the stream itself."""

    stage: str
    name: str
    model: type[M_co]

    @property
    def suffix(self) -> str:
        return f"{self.stage}/{self.name}"

    def key(self, cell: str) -> str:
        return f"{ROOT}/{cell}/{self.suffix}"


TRACKER_FRAME: Final[Stream[TrackerFrame]] = Stream("tracker", "frame", TrackerFrame)
TRACKER_TRIAL: Final[Stream[TrialInfo]] = Stream("tracker", "trial", TrialInfo)
PREDICTOR_HAND: Final[Stream[HandPrediction]] = Stream("predictor", "hand", HandPrediction)
SELECTOR_TARGET: Final[Stream[TargetDecision]] = Stream("selector", "target", TargetDecision)
EXECUTOR_STATE: Final[Stream[RobotState]] = Stream("executor", "state", RobotState)
EXECUTOR_EVENT: Final[Stream[ExecutorEvent]] = Stream("executor", "event", ExecutorEvent)
RECORDER_TRIAL: Final[Stream[TrialSummary]] = Stream("recorder", "trial", TrialSummary)

STREAMS: Final[tuple[Stream[Message], ...]] = (
    TRACKER_FRAME,
    TRACKER_TRIAL,
    PREDICTOR_HAND,
    SELECTOR_TARGET,
    EXECUTOR_STATE,
    EXECUTOR_EVENT,
    RECORDER_TRIAL,
)
_BY_SUFFIX: dict[str, type[Message]] = {s.suffix: s.model for s in STREAMS}
_REPLIES: dict[str, type[Reply]] = {"config": ServiceConfig, "status": ServiceStatus}


def all_streams(cell: str = "*") -> str:
    return f"{ROOT}/{cell}/**"


def liveliness(cell: str, service: str) -> str:
    return f"{ROOT}/{cell}/alive/{service}"


def config_key(cell: str, service: str) -> str:
    return f"{ROOT}/{cell}/{service}/config"


def status_key(cell: str, service: str) -> str:
    return f"{ROOT}/{cell}/{service}/status"


@dataclass(frozen=True)
class ParsedKey:
    cell: str
    suffix: str
    model: type[BaseModel] | None  # a Message's, or a Reply's (status, config)


@functools.lru_cache(maxsize=4096)  # every sample is parsed; a service sees few distinct keys
def parse_key(key: str) -> ParsedKey:
    """Split a concrete key into cell and stream and name the model it carries (None if unknown)."""
    parts = str(key).split("/")
    if len(parts) != 4 or parts[0] != ROOT:
        return ParsedKey(cell="", suffix=str(key), model=None)
    cell, suffix = parts[1], f"{parts[2]}/{parts[3]}"
    model: type[BaseModel] | None = _BY_SUFFIX.get(suffix)
    if model is None and parts[2] in SERVICES:
        model = _REPLIES.get(parts[3])
    return ParsedKey(cell=cell, suffix=suffix, model=model)
