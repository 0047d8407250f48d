"""Files other processes may read while this one writes them (the executor's library cache, the
kinematics' URDF): shared, so that neither imports the other for it."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import IO


def write_atomically(path: Path, write: Callable[[IO[bytes]], object]) -> Path:
    """``write`` into a file of this writer's own beside ``path``, then rename it over ``path``: a
    reader sees the old file or the whole new one, never a partial one, however many processes
    (forked evaluation workers, a service and a test) write the same path at once."""
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, partial = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".partial")
    try:
        with os.fdopen(handle, "wb") as out:
            write(out)
        os.replace(partial, path)
    except BaseException:
        os.unlink(partial)
        raise
    return path
