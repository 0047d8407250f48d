"""The ros2 adapter's settings (``deploy/services/ros2.toml``, ``HAPTICFLOW_ROS2_*``, flags)."""

from __future__ import annotations

from pathlib import Path

from pydantic import Field

from schemas.scene import DEFAULT_SCENE
from services.runtime.settings import ServiceSettings, settings_config


class Ros2Settings(ServiceSettings):
    model_config = settings_config("ros2")
    scene: Path = Field(
        default=DEFAULT_SCENE,
        description="Scene TOML: the target points' positions and the robot base frame (header.frame_id).",
    )
    library: Path | None = Field(
        default=None,
        description="The executor's trajectory library (run/cache/trajectories-NAME.npz, which"
        " `hapticflow library --speed-profile NAME` links to the executor's file; make up passes its"
        " profile's): each segment's planned path on .../segments. Unset or missing: no segment"
        " trajectories (counted as skipped_no_library).",
    )
    custom_types: bool = Field(
        default=True,
        description="Also every message with all its fields as hapticflow_msgs"
        " (schemas/ros2/hapticflow_msgs): .../tracker/frame, .../selector/target ... (a ROS side needs"
        " the package built to read them).",
    )
