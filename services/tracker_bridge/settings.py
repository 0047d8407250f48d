"""The tracker bridge's settings (``config/tracker_bridge.toml``, ``HF_TRACKER_BRIDGE_*``, flags)."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field

from schemas.lsl import DEFAULT_PREFIX, stream_name
from services.runtime.settings import ServiceSettings, settings_config

DOWNSTREAM = ("predictor", "selector", "executor", "recorder")
LSL_TRACKER = stream_name(DEFAULT_PREFIX, "tracker")  # where hapticflow lsl-replay plays a session out
LSL_TRIALS = stream_name(DEFAULT_PREFIX, "trials")


class BridgeSettings(ServiceSettings):
    model_config = settings_config("tracker_bridge")
    sessions: list[Path] = Field(default_factory=list, description="Session files (default: all bundled).")
    pacing: Literal["realtime", "speedup", "acked"] = "realtime"
    speed: float = Field(default=1.0, gt=0, description="Replay speed factor for 'speedup'.")
    loop: bool = False
    inflight: int = Field(default=1, ge=1, description="Frames ahead of the last acknowledged one ('acked').")
    ack_timeout_s: float = Field(default=2.0, gt=0)
    wait_for: list[str] = Field(
        default_factory=lambda: list(DOWNSTREAM),
        description="Services whose liveliness tokens must be up before replay.",
    )
    wait_timeout_s: float = Field(default=60.0, gt=0)
    exit_when_done: bool = True
    source: Literal["sessions", "udp", "lsl"] = Field(
        default="sessions", description="Recorded sessions, or a live tracker over UDP or LSL."
    )
    udp_listen: str = Field(
        default="127.0.0.1:7460",
        description="host:port of the live UDP JSON source; beyond loopback only with udp_allow.",
    )
    udp_allow: list[str] = Field(
        default_factory=list,
        description="Addresses or networks (ADDRESS[/PREFIX]) the live source takes samples from, besides"
        " loopback; the rest are dropped and counted (sender_refused).",
    )
    lsl_streams: list[str] = Field(
        default_factory=lambda: [f"name={LSL_TRACKER}"],
        description="The LSL tracker streams (name=, type= or source_id=; ';channels=...' maps a stream's"
        " channels): one carries the hand, others the head or the gaze (schemas/lsl.py).",
    )
    lsl_markers: str = Field(
        default=f"name={LSL_TRIALS}", description="The LSL stream of trial markers ('' for none)."
    )
    lsl_resolve_s: float = Field(default=1.0, gt=0, description="Each look for an LSL stream, s.")
    live_session: str = Field(default="live", description="Session id of live frames.")
    plan: Path | None = Field(default=None, description="A replay plan (JSON): trials side by side.")
