"""The recorder's settings (``config/recorder.toml``, ``HF_RECORDER_*``, flags) and its file's name."""

from __future__ import annotations

from datetime import datetime
from pathlib import Path

from pydantic import Field

from schemas.scene import DEFAULT_SCENE
from services.runtime.settings import ServiceSettings, settings_config


class RecorderSettings(ServiceSettings):
    model_config = settings_config("recorder")
    cell: str = "*"
    out_dir: Path = Path("run/recordings")
    out_file: Path | None = Field(default=None, description="Exact file to write (else a timestamped one).")
    flush_s: float = Field(
        default=0.0,
        ge=0,
        description="Close a chunk at least this often; 0: write each message unchunked and"
        " flush it (a kill -9 loses nothing received; bulk replays set 1.0 for zstd chunks).",
    )
    trial_grace_s: float = Field(default=2.0, gt=0, description="Wait this long for a trial's last answers.")
    trial_idle_s: float = Field(
        default=30.0,
        gt=0,
        description="An open trial with no frame for this long is closed as expired (counted, freed).",
    )
    scene: Path = DEFAULT_SCENE
    scene_3d: bool = Field(
        default=True,
        description="Write the cell as a 3D scene beside the data (Foxglove's SceneUpdate and"
        " FrameTransforms on scene/<cell>/...), for Foxglove's 3D panel.",
    )

    def recording_path(self, cell: str, now: datetime) -> Path:
        """The file to write: ``out_file``, else a new timestamped one in ``out_dir``."""
        return self.out_file or fresh_path(
            self.out_dir / f"{now:%Y%m%dT%H%M%S}-{cell.replace('*', 'all')}.mcap"
        )


def fresh_path(path: Path) -> Path:
    """``path``, or ``<stem>-1.mcap``, ``-2`` … if it exists: a recorder restarted within the second
    it started in (supervisord restarts a crashed one at once) must not truncate the file of the
    one before, which holds everything up to its last flush."""
    candidate, n = path, 0
    while candidate.exists():
        n += 1
        candidate = path.with_name(f"{path.stem}-{n}{path.suffix}")
    return candidate
