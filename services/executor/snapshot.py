"""``hapticflow snapshot``: the scene rendered headless to a PNG (pybullet's TinyRenderer).

The UR5 with its prop presenting a chosen point, the interaction points (green), the safe
points (blue), the partition plane (its outline, dark grey) and the human sphere (red), seen
from above, beside the plane.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from schemas.scene import Scene
from services.executor.robot import SimUR5, point_configurations

GREEN, BLUE, RED, GREY = (
    (0.2, 0.75, 0.3, 1.0),
    (0.2, 0.4, 0.95, 1.0),
    (0.95, 0.55, 0.5, 1.0),
    (0.35, 0.35, 0.35, 1.0),
)


def snapshot(scene: Scene, out: Path, point: int | None = None, size: tuple[int, int] = (960, 720)) -> Path:
    from PIL import Image

    robot = SimUR5(scene)
    pb, client = robot.pb, robot.client
    try:
        if point is not None:
            robot.place(point_configurations(scene)[point])
        for p in scene.points:
            shape = pb.createVisualShape(
                pb.GEOM_SPHERE,
                radius=0.018,
                rgbaColor=GREEN if p.kind == "interaction" else BLUE,
                physicsClientId=client,
            )
            pb.createMultiBody(0, baseVisualShapeIndex=shape, basePosition=p.position, physicsClientId=client)
        human = pb.createVisualShape(
            pb.GEOM_SPHERE, radius=scene.human.radius, rgbaColor=RED, physicsClientId=client
        )
        pb.createMultiBody(
            0, baseVisualShapeIndex=human, basePosition=scene.human.centre, physicsClientId=client
        )
        # the partition plane: the outline of a 1.4 × 0.9 m rectangle through the point of the
        # plane nearest the base (drawn as a frame, so it hides nothing)
        n = np.array(scene.partition.normal)
        centre = n * scene.partition.offset + np.array([0.0, 0.0, 0.15])
        along = np.cross((0.0, 0.0, 1.0), n)
        along /= np.linalg.norm(along)
        orientation = pb.getQuaternionFromEuler((0.0, 0.0, math.atan2(n[1], n[0])))
        for offset, half in (
            (along * 0.7, (0.004, 0.004, 0.45)),
            (-along * 0.7, (0.004, 0.004, 0.45)),
            (np.array([0.0, 0.0, 0.45]), (0.004, 0.7, 0.004)),
            (np.array([0.0, 0.0, -0.45]), (0.004, 0.7, 0.004)),
        ):
            bar = pb.createVisualShape(pb.GEOM_BOX, halfExtents=half, rgbaColor=GREY, physicsClientId=client)
            pb.createMultiBody(
                0,
                baseVisualShapeIndex=bar,
                basePosition=tuple(centre + offset),
                baseOrientation=orientation,
                physicsClientId=client,
            )
        width, height = size
        view = pb.computeViewMatrix(
            cameraEyePosition=(0.9, -1.7, 1.2),
            cameraTargetPosition=(-0.4, -0.45, 0.1),
            cameraUpVector=(0, 0, 1),
        )
        projection = pb.computeProjectionMatrixFOV(fov=50, aspect=width / height, nearVal=0.05, farVal=6.0)
        _, _, rgba, _, _ = pb.getCameraImage(
            width,
            height,
            view,
            projection,
            renderer=pb.ER_TINY_RENDERER,
            lightDirection=(-1.0, 1.0, 2.0),
            shadow=0,
            physicsClientId=client,
        )
        pixels = np.reshape(np.asarray(rgba, dtype=np.uint8), (height, width, 4))
        out.parent.mkdir(parents=True, exist_ok=True)
        Image.fromarray(pixels[:, :, :3]).save(out)
        return out
    finally:
        robot.close()
