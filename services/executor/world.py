"""A pybullet world holding the UR5 and the human sphere, and the pool that lets many arms share one.

A world answers geometry for whatever joints were last set in it, so arms that set their own joints
before each query (``SimUR5._sync``) can share one: an executor serving 100 cells keeps one world
(~28 MB) instead of one per cell. Answers depend only on the joints set, not on the world's history
(bodies, links and collision pairs are the same in every world of a scene), so sharing changes no
value.
"""

from __future__ import annotations

import functools
import math
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from schemas.scene import Scene
from services.kinematics import ur5

_URDF_DIR = tempfile.TemporaryDirectory(prefix="hapticflow-ur5-")  # removed at exit


def base_transform(scene: Scene) -> np.ndarray:
    """Robot base in the scene frame (its placement is a scene parameter)."""
    c, s = math.cos(scene.robot.yaw_rad), math.sin(scene.robot.yaw_rad)
    return ur5.pose(scene.robot.position, np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]))


@functools.lru_cache(maxsize=8)
def _urdf_for(prop_offset: tuple[float, float, float]) -> Path:
    """One URDF file per prop offset for the whole process (every simulated arm and twin)."""
    name = "ur5-" + "_".join(f"{c:.6f}" for c in prop_offset) + ".urdf"
    return ur5.write_urdf(Path(_URDF_DIR.name) / name, prop_offset)


@dataclass  # not frozen: which joints it holds changes with every query, its users with the arms
class World:
    """One pybullet DIRECT client with the UR5 (its base placed as the scene has it) and the human
    sphere; ``applied`` is the (q, qd) its joints hold now, whichever arm set them."""

    client: int
    body: int
    human: int
    links: dict[str, int]  # URDF link name → pybullet link index
    segment: dict[int, int]  # pybullet link index → chain segment (base 0, link k → k, flange/prop 6)
    collision_pairs: list[tuple[int, int]]  # links with geometry that are not chain neighbours
    applied: tuple[bytes, bytes] | None = None
    users: int = 0  # arms sharing it (a pooled world is freed when none is left)


def connect(pb: Any, scene: Scene, urdf_dir: Path | None = None) -> World:
    """A new world for ``scene`` (``urdf_dir``: write the URDF there instead of the process's one)."""
    client = pb.connect(pb.DIRECT)
    offset = scene.prop_offset
    path = ur5.write_urdf(urdf_dir / "ur5.urdf", offset) if urdf_dir else _urdf_for(offset)
    base = base_transform(scene)
    orientation = pb.getQuaternionFromEuler((0.0, 0.0, scene.robot.yaw_rad))
    body = pb.loadURDF(
        str(path),
        basePosition=tuple(base[:3, 3]),
        baseOrientation=orientation,
        useFixedBase=True,
        flags=pb.URDF_USE_SELF_COLLISION,
        physicsClientId=client,
    )
    links = {
        pb.getJointInfo(body, j, physicsClientId=client)[12].decode(): j
        for j in range(pb.getNumJoints(body, physicsClientId=client))
    }
    segment = {-1: 0, **{j: min(j + 1, 6) for j in links.values()}}
    solid = [j for j in segment if pb.getCollisionShapeData(body, j, physicsClientId=client)]
    pairs = [(a, b) for a in solid for b in solid if a < b and abs(segment[a] - segment[b]) > 1]
    sphere = pb.createCollisionShape(pb.GEOM_SPHERE, radius=scene.human.radius, physicsClientId=client)
    human = pb.createMultiBody(0, sphere, basePosition=scene.human.centre, physicsClientId=client)
    return World(client, body, human, links, segment, pairs)


class WorldPool:
    """One world per scene, shared by the arms that ask for it, freed when the last lets go."""

    def __init__(self) -> None:
        self._worlds: dict[Scene, World] = {}

    def acquire(self, pb: Any, scene: Scene) -> World:
        world = self._worlds.get(scene)
        if world is None:
            world = self._worlds[scene] = connect(pb, scene)
        world.users += 1
        return world

    def release(self, pb: Any, scene: Scene, world: World) -> None:
        world.users -= 1
        if world.users > 0:
            return
        if self._worlds.get(scene) is world:
            del self._worlds[scene]
        pb.disconnect(world.client)

    @property
    def worlds(self) -> int:
        """How many worlds the pool holds (one per scene some arm uses)."""
        return len(self._worlds)


SHARED = WorldPool()  # pybullet clients are per process, so is the pool
