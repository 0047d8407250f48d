"""The executor's trajectory library read as data: each segment's joint path, for what shows or
exports the robot's plans (the ros2 adapter, the rosbag2 export) without the executor stage.

The file is the executor's cache, ``run/cache/trajectories-<key>.npz`` (``services/executor/library.py``,
``_save``; its key is the scene's and the speed profile's, so a cache holds one file per pair:
``hapticflow library`` loads or builds the one the executor's settings name). Arrays:
``t_<a>_<b>`` (sample times from the segment's start, s, 125 Hz) and ``q_<a>_<b>`` (joint
positions, rad, one row per time, the UR joint order) for each segment a→b, and ``meta``, JSON with
``segments`` ([a, b, speed limit, clearance, via]) and ``unsafe``. A file that does not read so is a
``BadFile``. Segments planned online (from between points, a preemption) are in no library.
"""

from __future__ import annotations

import json
import re
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Final

import numpy as np

from services.dataio.errors import BadFile, unopenable
from services.dataio.mcap_records import exception_text

# the executor's cache folder (services/executor/library.py DEFAULT_CACHE, which dataio may not
# import: a stage): where `hapticflow library --speed-profile NAME` links trajectories-NAME.npz
DEFAULT_LIBRARY_DIR: Final = Path(__file__).resolve().parents[2] / "run" / "cache"
# a name link_named writes (a profile's name or its file's stem): no folder, no leading dot
PROFILE_NAME: Final = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.\-]*")


def library_for(profile: str, folder: Path = DEFAULT_LIBRARY_DIR) -> Path | None:
    """The library file ``hapticflow library --speed-profile <profile>`` links in ``folder``
    (``services/executor/library.py`` ``link_named``: ``trajectories-<profile>.npz``), whether
    or not it is there; None for a name no link has (one a recording carries may be anything)."""
    return folder / f"trajectories-{profile}.npz" if PROFILE_NAME.fullmatch(profile) else None


@dataclass(frozen=True)
class SegmentPath:
    start: int
    end: int
    via: tuple[int, ...]  # safe points the route passes through
    t: np.ndarray  # (N,) s from the segment's start
    q: np.ndarray  # (N, joints) rad


@dataclass(frozen=True)
class SegmentPaths:
    """One library file's segments, by (start, end)."""

    path: Path
    segments: Mapping[tuple[int, int], SegmentPath]

    def get(self, start: int, end: int, via: tuple[int, ...]) -> SegmentPath | None:
        """The segment start→end of this library, None if it has none or one by another route
        (then it is not the library the executor played: its ``segment_start`` names the route)."""
        found = self.segments.get((start, end))
        return found if found is not None and found.via == tuple(via) else None

    def joint_path(self, start: int, end: int, via: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray] | None:
        """``get``'s times and joints (``schemas.ros2.convert.PathOf``)."""
        found = self.get(start, end, via)
        return None if found is None else (found.t, found.q)


def load_segment_paths(path: Path | str) -> SegmentPaths:
    """Every segment of a library file."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            segments: dict[tuple[int, int], SegmentPath] = {}
            for a, b, _speed, _clearance, via in meta["segments"]:
                t, q = (
                    np.asarray(data[f"t_{a}_{b}"], dtype=float),
                    np.asarray(data[f"q_{a}_{b}"], dtype=float),
                )
                if t.ndim != 1 or q.ndim != 2 or len(t) != len(q) or len(t) == 0:
                    raise BadFile(
                        path, f"segment {a}->{b}", f"times {t.shape} and joints {q.shape} do not pair"
                    )
                segments[(int(a), int(b))] = SegmentPath(int(a), int(b), tuple(int(v) for v in via), t, q)
    except BadFile:
        raise
    except OSError as err:
        raise unopenable(path, err) from None
    except (KeyError, ValueError, TypeError, EOFError, zipfile.BadZipFile) as err:
        raise BadFile(path, None, f"not a trajectory library: {exception_text(err)}") from None
    return SegmentPaths(path, segments)
