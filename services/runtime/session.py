"""Open a Zenoh session from a profile file in ``deploy/zenoh/`` plus endpoint overrides."""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import zenoh

from services.runtime.credentials import Profile, check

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


def _get(config: zenoh.Config, key: str) -> Any:
    return json.loads(config.get_json(key))


def checked_profile(config: zenoh.Config, source: Path) -> Profile:
    """What ``services.runtime.credentials`` checks, read from the config Zenoh will open."""
    listen = _get(config, "listen/endpoints")
    mode = str(_get(config, "mode") or "peer")
    if isinstance(listen, dict):  # per-mode defaults: {"router": [...], "peer": [...]}
        listen = listen.get(mode, [])
    dictionary = _get(config, "transport/auth/usrpwd/dictionary_file")
    user, password = (
        _get(config, "transport/auth/usrpwd/user"),
        _get(config, "transport/auth/usrpwd/password"),
    )
    return Profile(
        source=source,
        mode=mode,
        listen=tuple(str(e) for e in listen or ()),
        connect=tuple(str(e) for e in _get(config, "connect/endpoints") or ()),
        user=None if user is None else str(user),
        password=None if password is None else str(password),
        dictionary=None if dictionary is None else Path(str(dictionary)),
    )


def open_session(
    profile: str | Path = "client",
    connect: Sequence[str] = (),
    listen: Sequence[str] = (),
    retry_s: float = 30.0,
) -> zenoh.Session:
    """Open a session, retrying for up to ``retry_s`` while the router is not up yet.

    Refuses (``CredentialsRefused``) a profile with known or exposed credentials, or listening
    openly off loopback, before anything is opened."""
    warning = check(checked_profile(load_config(profile, connect, listen), profile_path(profile)))
    if warning:
        log.warning("%s", warning)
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
