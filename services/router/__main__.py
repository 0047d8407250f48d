"""The Zenoh router as a Python process: ``hapticflow serve router``.

Nothing outside the venv is needed: the eclipse-zenoh wheel runs a full router in-process.
"""

from __future__ import annotations

import logging
import signal
import threading
from collections.abc import Sequence

from pydantic import Field

from services.runtime.session import open_session
from services.runtime.settings import ServiceSettings, parse_settings, settings_config


class RouterSettings(ServiceSettings):
    model_config = settings_config("router")
    zenoh: str = "router"
    listen: list[str] = Field(default_factory=list, description="Override the profile's listen endpoints.")


def main(argv: Sequence[str] | None = None) -> None:
    settings = parse_settings(RouterSettings, argv)
    log = logging.getLogger("hapticflow.router")
    log.info("settings %s", settings.model_dump_json())
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    session = open_session(settings.zenoh, settings.connect, settings.listen)
    log.info("router %s up", session.zid())
    try:
        stop.wait()
    finally:
        session.close()
        log.info("router stopped")


if __name__ == "__main__":
    import sys

    main(sys.argv[1:])
