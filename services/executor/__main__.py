"""Executor service: advances the robot to each target's stamp (``hapticflow serve executor``)."""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Literal

from pydantic import Field

from schemas import keys
from schemas.codec import DecodeError
from schemas.messages import TargetDecision
from schemas.scene import DEFAULT_SCENE, load_scene
from services.executor.core import KinematicExecutor
from services.runtime import Node, Received
from services.runtime.service import CellPublishers, serve
from services.runtime.settings import ServiceSettings, settings_config


class ExecutorSettings(ServiceSettings):
    model_config = settings_config("executor")
    executor: Literal["kinematic"] = "kinematic"
    speed_m_s: float = Field(default=0.25, gt=0, le=0.4)
    stale_timeout_s: float = Field(default=0.5, gt=0)
    scene: Path = DEFAULT_SCENE


def build(node: Node, settings: ExecutorSettings) -> Callable[[], None] | None:
    scene = load_scene(settings.scene)
    robots: dict[str, KinematicExecutor] = {}
    states = CellPublishers(node, keys.EXECUTOR_STATE)
    events = CellPublishers(node, keys.EXECUTOR_EVENT)

    def on_target(target: TargetDecision, received: Received) -> None:
        robot = robots.get(target.cell)
        if robot is None:
            robot = robots[target.cell] = KinematicExecutor(
                scene, settings.speed_m_s, settings.stale_timeout_s
            )
        try:
            snap = robot.step(target.stamp, target.point)
        except ValueError as err:
            node.reject(received.key, DecodeError("out_of_order", str(err)))
            return
        for event in snap.events:
            events.answer(
                target,
                received,
                event=event.kind,
                point_from=event.point_from,
                point_to=event.point_to,
                detail=event.detail,
            )
        states.answer(
            target,
            received,
            executor=robot.name,
            tcp_position=snap.prop,
            prop_position=snap.prop,
            segment_from=snap.segment_from,
            segment_to=snap.segment_to,
            target=snap.target,
            moving=snap.moving,
            human_distance_m=snap.human_distance_m,
        )

    node.subscribe(keys.SELECTOR_TARGET, on_target)
    return None


def main(argv: Sequence[str] | None = None) -> None:
    serve("executor", ExecutorSettings, build, argv)


if __name__ == "__main__":
    main(sys.argv[1:])
