"""Where a view goes: a file (headless), the native Rerun viewer, a running viewer, or a browser."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import rerun as rr

APPLICATION = "hapticflow"


@dataclass(frozen=True)
class Sink:
    save: Path | None = None  # an .rrd file, nothing opened
    viewer_url: str | None = None  # a running viewer's gRPC URL (rerun+http://host:9876/proxy)
    web: bool = False  # serve the web viewer (and the data over gRPC) from this process

    def open(self, recording_id: str | None = None) -> tuple[rr.RecordingStream, str]:
        """The recording stream, and a line saying where to look."""
        rec = rr.RecordingStream(APPLICATION, recording_id=recording_id)
        if self.save is not None:
            self.save.parent.mkdir(parents=True, exist_ok=True)
            rec.save(self.save)
            return rec, f"writing {self.save} (open it with: rerun {self.save})"
        if self.viewer_url is not None:
            rec.connect_grpc(self.viewer_url)
            return rec, f"sending to the Rerun viewer at {self.viewer_url}"
        if self.web:
            url = rec.serve_grpc()
            rr.serve_web_viewer(connect_to=url, open_browser=False)
            return rec, f"web viewer on http://localhost:9090/?url={url} (data at {url})"
        rec.spawn()
        return rec, "spawned the Rerun viewer"
