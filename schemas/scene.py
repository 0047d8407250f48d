"""The scene as data: interaction and safe points, partition plane, human sphere, robot and prop.

Loaded from a TOML file in ``deploy/scene/`` and validated here, so a new cockpit is a new file.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from schemas.messages import Vec3

DEFAULT_SCENE = Path(__file__).resolve().parent.parent / "deploy" / "scene" / "lobbybot.toml"


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class ScenePoint(_Strict):
    id: int
    kind: Literal["interaction", "safe"]
    position: Vec3


class PartitionPlane(_Strict):
    """Points p with ``normal·p > offset`` lie on the robot's side (free space)."""

    normal: Vec3
    offset: float

    @model_validator(mode="after")
    def _unit(self) -> PartitionPlane:
        norm = math.sqrt(sum(c * c for c in self.normal))
        if abs(norm - 1.0) > 1e-3:
            raise ValueError(f"partition normal {self.normal} has length {norm:.4f}, expected 1")
        return self

    def signed_distance(self, p: Vec3) -> float:
        return sum(n * c for n, c in zip(self.normal, p, strict=True)) - self.offset


class HumanSphere(_Strict):
    centre: Vec3
    radius: float = Field(gt=0)


class RobotBase(_Strict):
    position: Vec3 = (0.0, 0.0, 0.0)
    yaw_rad: float = 0.0
    frame: Literal["base", "base_link"] = "base"


class Scene(_Strict):
    name: str
    source: str
    points: tuple[ScenePoint, ...]
    partition: PartitionPlane
    human: HumanSphere
    robot: RobotBase
    prop_offset: Vec3 = Field(description="Prop centre in the flange frame, m.")
    prop_tilt_deg: float = Field(
        default=60.0,
        ge=0,
        le=90,
        description="Prop presentation: the flange z axis points away from the base towards the point's"
        " azimuth, tilted this far below horizontal.",
    )
    safe_plane_tolerance_m: float = 0.01

    @model_validator(mode="after")
    def _consistent(self) -> Scene:
        ids = [p.id for p in self.points]
        if len(set(ids)) != len(ids):
            raise ValueError(f"duplicate point ids in {sorted(ids)}")
        for p in self.points:
            if p.kind == "safe":
                d = self.partition.signed_distance(p.position)
                if abs(d) > self.safe_plane_tolerance_m:
                    raise ValueError(
                        f"safe point {p.id} at {p.position} is {d:+.3f} m off the partition plane"
                    )
            else:
                gap = math.dist(p.position, self.human.centre) - self.human.radius
                if gap <= 0:
                    raise ValueError(f"interaction point {p.id} at {p.position} lies inside the human sphere")
        if not any(p.kind == "interaction" for p in self.points):
            raise ValueError("a scene needs at least one interaction point")
        return self

    def point(self, point_id: int) -> ScenePoint:
        for p in self.points:
            if p.id == point_id:
                return p
        raise KeyError(f"no point {point_id} in scene {self.name!r} (ids {[p.id for p in self.points]})")

    @property
    def interaction(self) -> tuple[ScenePoint, ...]:
        return tuple(p for p in self.points if p.kind == "interaction")

    @property
    def safe(self) -> tuple[ScenePoint, ...]:
        return tuple(p for p in self.points if p.kind == "safe")

    def human_distance(self, p: Vec3) -> float:
        """Distance from p to the human sphere's surface (negative inside)."""
        return math.dist(p, self.human.centre) - self.human.radius


def load_scene(path: Path | str = DEFAULT_SCENE) -> Scene:
    with open(path, "rb") as f:
        return Scene.model_validate(tomllib.load(f))
