"""Open a Zenoh session from a profile file in ``deploy/zenoh/`` plus endpoint overrides."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import zenoh

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"
PROFILES = DEPLOY / "zenoh"


def profile_path(profile: str | Path) -> Path:
    """A profile name (``router``, ``client``, ``peer``) or a path to a json5 file."""
    path = Path(profile)
    if path.suffix == ".json5" or path.exists():
        return path
    candidate = PROFILES / f"{profile}.json5"
    if not candidate.exists():
        known = sorted(p.stem for p in PROFILES.glob("*.json5"))
        raise FileNotFoundError(f"no Zenoh profile {profile!r}; known: {known}")
    return candidate


def load_config(profile: str | Path, connect: Sequence[str] = (), listen: Sequence[str] = ()) -> zenoh.Config:
    config = zenoh.Config.from_file(str(profile_path(profile)))
    if connect:
        config.insert_json5("connect/endpoints", json.dumps(list(connect)))
    if listen:
        config.insert_json5("listen/endpoints", json.dumps(list(listen)))
    return config


def open_session(
    profile: str | Path = "client", connect: Sequence[str] = (), listen: Sequence[str] = ()
) -> zenoh.Session:
    return zenoh.open(load_config(profile, connect, listen))
