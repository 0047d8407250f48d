"""Open a Zenoh session from a profile file in ``deploy/zenoh/`` plus endpoint overrides."""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Sequence
from pathlib import Path

import zenoh

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"
PROFILES = DEPLOY / "zenoh"
log = logging.getLogger("hapticflow.runtime")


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
    profile: str | Path = "client",
    connect: Sequence[str] = (),
    listen: Sequence[str] = (),
    retry_s: float = 30.0,
) -> zenoh.Session:
    """Open a session, retrying for up to ``retry_s`` while the router is not up yet."""
    deadline = time.monotonic() + retry_s
    delay = 0.05
    while True:
        try:
            return zenoh.open(load_config(profile, connect, listen))
        except zenoh.ZError as err:
            if time.monotonic() + delay > deadline:
                raise
            log.info("Zenoh not reachable yet (%s); retrying in %.2f s", str(err).split("!")[0], delay)
            time.sleep(delay)
            delay = min(delay * 2, 1.0)
