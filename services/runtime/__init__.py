"""The one place that talks to Zenoh: sessions, typed pub/sub through the codec, counters, shutdown."""

from services.runtime.node import Node, Received
from services.runtime.session import open_session
from services.runtime.settings import ServiceSettings

__all__ = ["Node", "Received", "ServiceSettings", "open_session"]
