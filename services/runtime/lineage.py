"""The header fields a derived message inherits from its input (lineage and wall times)."""

from __future__ import annotations

import time
from typing import TypedDict

from schemas.messages import Derived, Message
from services.runtime.node import Received


class Lineage(TypedDict):
    """The header of a ``Derived`` message answering ``source``: ``Model(**header, ...)``."""

    cell: str
    seq: int
    stamp: float
    frame_seq: int
    frame_wall: float
    recv_wall: float
    pub_wall: float


def lineage(source: Message, received: Received, seq: int) -> Lineage:
    """cell, seq, stamp, frame_seq and the three wall times for a message derived from ``source``."""
    if isinstance(source, Derived):
        frame_wall = source.frame_wall
    else:  # a tracker frame: its publication time rides in the attachment
        frame_wall = received.pub_wall if received.pub_wall is not None else received.recv_wall
    return Lineage(
        cell=source.cell,
        seq=seq,
        stamp=source.stamp,
        frame_seq=source.frame_seq,
        frame_wall=frame_wall,
        recv_wall=received.recv_wall,
        pub_wall=time.time(),
    )
