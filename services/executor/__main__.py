"""Executor service: advances the robot to each target's stamp (``hapticflow serve executor``).

``executor = "ur5"`` (default): the pybullet UR5 playing the trajectory library (built before the
run: ``hapticflow library``, cached per scene); ``"kinematic"``: the straight-line stand-in. In real
time, a cell whose targets stop is held once its last target is older than the timeout, even if no
further target comes. A process serving ``*`` can run cells in different modes: ``cell_modes``
maps cell-name patterns (fnmatch, first match wins) to a mode, e.g. on the command line
``--cell-modes '{"*-preempt-*": "preempt"}'``; other cells take ``mode``. Serving ``*``, a cell idle
for ``idle_cell_s`` is forgotten: its robot stopped if it still moves, then dropped with its
pybullet worlds; a new target for it starts a new robot where that target is.
"""

from __future__ import annotations

import heapq
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Literal, cast, get_args

from pydantic import Field, field_validator
from scipy.spatial.transform import Rotation

from schemas import keys
from schemas.codec import DecodeError
from schemas.messages import TargetDecision
from schemas.scene import DEFAULT_SCENE, Scene, load_scene
from services.executor.core import Event, KinematicExecutor, RobotSnapshot
from services.executor.library import DEFAULT_CACHE, Library, Limits, load_or_build
from services.executor.ur5_core import UR5Executor
from services.runtime import Node, Received
from services.runtime.cells import for_cell
from services.runtime.memory import return_freed_memory
from services.runtime.service import answer, serve
from services.runtime.settings import ServiceSettings, settings_config

Mode = Literal["complete", "preempt"]
MODES: tuple[str, ...] = get_args(Mode)


class ExecutorSettings(ServiceSettings):
    model_config = settings_config("executor")
    executor: Literal["ur5", "kinematic"] = "ur5"
    mode: Mode = Field(
        default="complete", description="complete: the paper's (finish, then go); preempt: replan at once."
    )
    cell_modes: dict[str, str] = Field(
        default_factory=dict,
        description='Mode by cell-name pattern (fnmatch, first match wins; else mode): {"*-b": "preempt"}.',
    )
    speed_m_s: float = Field(default=0.25, gt=0, le=0.4, description="Kinematic stand-in's speed.")
    stale_timeout_s: float = Field(default=0.5, gt=0)
    clock: Literal["frames", "wall"] = Field(
        default="frames",
        description="frames: the arm advances to each target's stamp (replays, any speed);"
        " wall: also every 8 ms of wall time between targets (real time: servoJ at 125 Hz).",
    )
    min_clearance_m: float = Field(default=Limits.min_clearance_m, gt=0, description="Robot to the person.")
    idle_release_s: float = Field(
        default=10.0,
        gt=0,
        description="Release an idle cell's simulation worlds after this long without a target"
        " (memory); reloaded on the next target.",
    )
    scene: Path = DEFAULT_SCENE
    library_cache: Path = DEFAULT_CACHE

    @field_validator("cell_modes")
    @classmethod
    def _known_modes(cls, value: dict[str, str]) -> dict[str, str]:
        for pattern, mode in value.items():
            if mode not in MODES:
                raise ValueError(f"cell_modes[{pattern!r}] = {mode!r}: a mode is one of {', '.join(MODES)}")
        return value

    def mode_of(self, cell: str) -> Mode:
        """The mode of ``cell``'s robot: the first ``cell_modes`` pattern it matches, else ``mode``."""
        return cast(Mode, for_cell(cell, self.cell_modes, self.mode))


Robot = UR5Executor | KinematicExecutor


def load_library(settings: ExecutorSettings) -> Library | None:
    if settings.executor != "ur5":
        return None
    limits = Limits(min_clearance_m=settings.min_clearance_m)
    return load_or_build(load_scene(settings.scene), settings.library_cache, limits)


def make_robot(settings: ExecutorSettings, scene: Scene, library: Library | None, cell: str) -> Robot:
    """``cell``'s robot as these settings have it (the evaluation's in-process chain uses it too)."""
    if library is None:
        return KinematicExecutor(scene, settings.speed_m_s, settings.stale_timeout_s)
    limits = Limits(min_clearance_m=settings.min_clearance_m)
    return UR5Executor(scene, library, settings.mode_of(cell), settings.stale_timeout_s, limits)


def event_fields(event: Event) -> dict[str, Any]:
    """An ``ExecutorEvent``'s fields (the evaluation's in-process chain records the same)."""
    return {
        "event": event.kind,
        "point_from": event.point_from,
        "point_to": event.point_to,
        "detail": event.detail,
        "at_stamp": event.at,
        "via": event.via,
    }


def state_fields(robot: Robot, snap: RobotSnapshot) -> dict[str, Any]:
    """A ``RobotState``'s fields after a step (the in-process chain records the same)."""
    pose = snap.tcp_pose
    return {
        "executor": robot.name,
        "joints": snap.joints,
        "joint_velocities": snap.joint_velocities,
        "tcp_position": tuple(pose[:3]) if pose else snap.prop,
        "tcp_orientation": tuple(Rotation.from_rotvec(pose[3:]).as_quat()) if pose else None,
        "prop_position": snap.prop,
        "segment_from": snap.segment_from,
        "segment_to": snap.segment_to,
        "target": snap.target,
        "moving": snap.moving,
        "human_distance_m": snap.human_distance_m,
        "mode": robot.mode if isinstance(robot, UR5Executor) else None,
        "prop_path_m": snap.prop_path_m,
    }


def restarted(previous: TargetDecision, target: TargetDecision) -> bool:
    """``target`` comes from frames that started again: earlier frame lineage and session time
    than the previous target of its cell (a late old target would have a lower selector seq, which
    the node refuses before this)."""
    return target.frame_seq < previous.frame_seq and target.stamp < previous.stamp


def build(node: Node, settings: ExecutorSettings) -> Callable[[], None] | None:
    scene = load_scene(settings.scene)
    library = load_library(settings)  # from the cache: built in ``prepare`` if it was missing
    robots: dict[str, Robot] = {}
    last: dict[str, tuple[TargetDecision, Received, float]] = {}  # cell → last target, its wall time
    # the idle loop's cells: a UR5 cell is run between targets until it holds (after a hold nothing
    # happens before a new target, which adds it again); a held cell waits in ``releases`` (by the
    # wall time its worlds are freed) until its last target is ``idle_release_s`` old
    running: set[str] = set()
    releases: list[tuple[float, str, float]] = []  # heap of (release wall time, cell, its target's)
    freed = [False]  # worlds were released since the freed memory was last given back

    def close_robots() -> None:
        for robot in robots.values():
            if isinstance(robot, UR5Executor):
                robot.close()

    node.at_close(close_robots)

    def new_robot(cell: str) -> Robot:
        return make_robot(settings, scene, library, cell)

    def publish_events(target: TargetDecision, received: Received, happened: tuple[Event, ...]) -> None:
        for event in happened:
            answer(node, keys.EXECUTOR_EVENT, target, received, **event_fields(event))

    def on_target(target: TargetDecision, received: Received) -> None:
        robot = robots.get(target.cell)
        if robot is None:
            robot = robots[target.cell] = new_robot(target.cell)
        previous = last.get(target.cell)
        if previous is not None and restarted(previous[0], target):
            # the selector's seq went on (the node checked it) but the frames' lineage and session
            # time began again: the tracker restarted. Without this every target would be refused
            # as going back in time until the new stamps passed the old ones.
            node.log.warning(
                "cell %s: frames restarted (frame_seq %d after %d, stamp %.3f after %.3f):"
                " holding, then following the new session clock",
                target.cell, target.frame_seq, previous[0].frame_seq, target.stamp, previous[0].stamp,
            )  # fmt: skip
            robot.restart_clock(target.stamp)
            previous = None  # its clock is not this one's
        now = None  # real time: the session time now, from the previous target and the wall since
        if settings.clock == "wall" and previous is not None:
            now = previous[0].stamp + time.monotonic() - previous[2]
        try:
            snap = robot.step(target.stamp, target.point, now)
        except ValueError as err:
            node.reject(received.key, DecodeError("out_of_order", str(err)))
            return
        last[target.cell] = (target, received, time.monotonic())
        if isinstance(robot, UR5Executor):
            running.add(target.cell)
        publish_events(target, received, snap.events)
        answer(node, keys.EXECUTOR_STATE, target, received, **state_fields(robot, snap))

    def on_idle() -> None:
        """Between targets, in ``wall`` mode: run the arms' control loops up to now (session time
        estimated from the last target's stamp and the wall time since), holding a robot whose
        last target went stale while no new one came. In ``frames`` mode the arm moves only to a
        target's stamp, so nothing happens between targets (a wall-clock hold would make a slow
        replay differ from a fast one); a gap in the stamps is held in ``step``. A robot that is
        held (wall) or waiting (frames) leaves the loop; once its last target is
        ``idle_release_s`` old its simulation worlds are freed (the robot is kept: a new target
        goes on from the same joints, the worlds made again)."""
        for cell in list(running):
            target, received, wall = last[cell]
            robot = robots[cell]
            assert isinstance(robot, UR5Executor)
            if settings.clock == "wall" and not robot.holding:
                publish_events(target, received, robot.advance(target.stamp + time.monotonic() - wall))
            if robot.holding or settings.clock == "frames":
                running.discard(cell)
                heapq.heappush(releases, (wall + settings.idle_release_s, cell, wall))
        now_wall = time.monotonic()
        while releases and releases[0][0] <= now_wall:
            _, cell, wall = heapq.heappop(releases)
            held, kept = robots.get(cell), last.get(cell)  # none: the cell was forgotten since
            # only if no target came since it was held (a newer one re-queues it when it holds)
            if cell not in running and kept is not None and kept[2] == wall and isinstance(held, UR5Executor):
                held.release_geometry()
                freed[0] = True
        if freed[0]:  # once per batch of released worlds
            return_freed_memory()
            freed[0] = False

    def forget(cell: str) -> None:
        """Idle for ``idle_cell_s`` (serving ``*``): the cell's robot is brought to rest where it
        is, if it still moves, and dropped with its simulation worlds and last target (its
        publishers go with the cell); a new target for the cell starts a new robot."""
        robot = robots.pop(cell, None)
        last.pop(cell, None)
        running.discard(cell)  # its ``releases`` entries are skipped when they come up
        if robot is None:
            return
        if robot.stop():
            node.log.info("cell %s forgotten while its robot moved: stopped it first", cell)
        if isinstance(robot, UR5Executor):
            robot.close()
            freed[0] = True  # given back on the next idle call

    node.status_extra = lambda: {"robots": len(robots)} if settings.cell == "*" else {}
    node.on_cell_expired(forget)

    node.subscribe(keys.SELECTOR_TARGET, on_target)
    return on_idle


def prepare(settings: ExecutorSettings) -> None:
    """Build the library if the cache lacks it, before the service announces itself alive."""
    load_library(settings)


def main(argv: Sequence[str] | None = None) -> None:
    serve("executor", ExecutorSettings, build, argv, prepare=prepare, tick_s=0.002)  # 125 Hz loop


if __name__ == "__main__":
    main(sys.argv[1:])
