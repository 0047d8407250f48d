"""Executor service: advances the robot to each target's stamp (``hapticflow serve executor``).

``executor = "ur5"`` (default): the pybullet UR5 playing the trajectory library (built before the
run: ``hapticflow library``, cached per scene); ``"kinematic"``: the straight-line stand-in. In real
time, a cell whose targets stop is held once its last target is older than the timeout, even if no
further target comes.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Literal

from pydantic import Field
from scipy.spatial.transform import Rotation

from schemas import keys
from schemas.codec import DecodeError
from schemas.messages import TargetDecision
from schemas.scene import DEFAULT_SCENE, load_scene
from services.executor.core import Event, KinematicExecutor
from services.executor.library import DEFAULT_CACHE, Library, Limits, load_or_build
from services.executor.ur5_core import UR5Executor
from services.runtime import Node, Received
from services.runtime.service import CellPublishers, serve
from services.runtime.settings import ServiceSettings, settings_config


class ExecutorSettings(ServiceSettings):
    model_config = settings_config("executor")
    executor: Literal["ur5", "kinematic"] = "ur5"
    mode: Literal["complete", "preempt"] = Field(
        default="complete", description="complete: the paper's (finish, then go); preempt: replan at once."
    )
    speed_m_s: float = Field(default=0.25, gt=0, le=0.4, description="Kinematic stand-in's speed.")
    stale_timeout_s: float = Field(default=0.5, gt=0)
    clock: Literal["frames", "wall"] = Field(
        default="frames",
        description="frames: the arm advances to each target's stamp (replays, any speed);"
        " wall: also every 8 ms of wall time between targets (real time: servoJ at 125 Hz).",
    )
    min_clearance_m: float = Field(default=Limits.min_clearance_m, gt=0, description="Robot to the person.")
    scene: Path = DEFAULT_SCENE
    library_cache: Path = DEFAULT_CACHE


Robot = UR5Executor | KinematicExecutor


def load_library(settings: ExecutorSettings) -> Library | None:
    if settings.executor != "ur5":
        return None
    limits = Limits(min_clearance_m=settings.min_clearance_m)
    return load_or_build(load_scene(settings.scene), settings.library_cache, limits)


def build(node: Node, settings: ExecutorSettings) -> Callable[[], None] | None:
    scene = load_scene(settings.scene)
    library = load_library(settings)  # from the cache: built in ``prepare`` if it was missing
    robots: dict[str, Robot] = {}
    last: dict[str, tuple[TargetDecision, Received, float]] = {}  # cell → last target, its wall time
    states = CellPublishers(node, keys.EXECUTOR_STATE)
    events = CellPublishers(node, keys.EXECUTOR_EVENT)

    def close_robots() -> None:
        for robot in robots.values():
            if isinstance(robot, UR5Executor):
                robot.close()

    node.at_close(close_robots)

    def new_robot() -> Robot:
        if library is None:
            return KinematicExecutor(scene, settings.speed_m_s, settings.stale_timeout_s)
        limits = Limits(min_clearance_m=settings.min_clearance_m)
        return UR5Executor(scene, library, settings.mode, settings.stale_timeout_s, limits)

    def publish_events(target: TargetDecision, received: Received, happened: tuple[Event, ...]) -> None:
        for event in happened:
            events.answer(
                target,
                received,
                event=event.kind,
                point_from=event.point_from,
                point_to=event.point_to,
                detail=event.detail,
            )

    def on_target(target: TargetDecision, received: Received) -> None:
        robot = robots.get(target.cell)
        if robot is None:
            robot = robots[target.cell] = new_robot()
        try:
            snap = robot.step(target.stamp, target.point)
        except ValueError as err:
            node.reject(received.key, DecodeError("out_of_order", str(err)))
            return
        last[target.cell] = (target, received, time.monotonic())
        publish_events(target, received, snap.events)
        pose = snap.tcp_pose
        states.answer(
            target,
            received,
            executor=robot.name,
            joints=snap.joints,
            joint_velocities=snap.joint_velocities,
            tcp_position=tuple(pose[:3]) if pose else snap.prop,
            tcp_orientation=tuple(Rotation.from_rotvec(pose[3:]).as_quat()) if pose else None,
            prop_position=snap.prop,
            segment_from=snap.segment_from,
            segment_to=snap.segment_to,
            target=snap.target,
            moving=snap.moving,
            human_distance_m=snap.human_distance_m,
        )

    def on_idle() -> None:
        """Between targets: in ``wall`` mode run the arms' control loops up to now (session time
        estimated from the last target's stamp and the wall time since); in either mode hold a
        robot whose last target went stale while no new one came."""
        for cell, (target, received, wall) in last.items():
            robot = robots[cell]
            if not isinstance(robot, UR5Executor):
                continue
            now = target.stamp + time.monotonic() - wall
            happened = robot.advance(now) if settings.clock == "wall" else robot.hold_if_stale(now)
            publish_events(target, received, happened)

    node.subscribe(keys.SELECTOR_TARGET, on_target)
    return on_idle


def prepare(settings: ExecutorSettings) -> None:
    """Build the library if the cache lacks it, before the service announces itself alive."""
    load_library(settings)


def main(argv: Sequence[str] | None = None) -> None:
    serve("executor", ExecutorSettings, build, argv, prepare=prepare, tick_s=0.002)  # 125 Hz loop


if __name__ == "__main__":
    main(sys.argv[1:])
