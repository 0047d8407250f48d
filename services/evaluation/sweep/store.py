"""Finished runs kept by key (``SweepTask.key``): a JSON file each, written whole or not at all, so
a sweep stopped at any moment (a killed driver, a lost node) keeps what had finished and the next
start runs only the rest. The code's version is a hash of what decides the results: the package's
sources, the services' settings files, the scenes and the locked dependencies."""

from __future__ import annotations

import functools
import hashlib
import json
import os
from pathlib import Path
from typing import Any

from services.stack import REPO

VERSIONED = (
    "schemas/**/*.py",
    "services/**/*.py",
    "deploy/services/*.toml",
    "deploy/scene/*.toml",
    "requirements.lock",
)


@functools.cache
def code_version(root: Path = REPO) -> str:
    digest = hashlib.sha256()
    for pattern in VERSIONED:
        for path in sorted(root.glob(pattern)):
            if "__pycache__" in path.parts:
                continue
            digest.update(path.relative_to(root).as_posix().encode() + b"\0")
            digest.update(path.read_bytes() + b"\0")
    return digest.hexdigest()[:16]


class ResultStore:
    def __init__(self, folder: Path) -> None:
        self.folder = folder
        folder.mkdir(parents=True, exist_ok=True)

    def _path(self, key: str) -> Path:
        return self.folder / f"{key}.json"

    def get(self, key: str) -> dict[str, Any] | None:
        try:
            value: dict[str, Any] = json.loads(self._path(key).read_text())
            return value
        except FileNotFoundError:
            return None
        except json.JSONDecodeError:  # not ours (written whole or not at all): run it again
            return None

    def put(self, key: str, value: dict[str, Any]) -> None:
        path = self._path(key)
        partial = path.with_name(f".{path.name}.{os.getpid()}.part")
        partial.write_text(json.dumps(value))
        os.replace(partial, path)  # atomic: a reader sees the whole result or none

    def __contains__(self, key: str) -> bool:
        return self._path(key).exists()
