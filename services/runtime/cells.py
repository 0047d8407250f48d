"""Per-cell settings: a service serving ``*`` may set something per cell by name pattern."""

from __future__ import annotations

from collections.abc import Mapping
from fnmatch import fnmatchcase
from typing import TypeVar

T = TypeVar("T")


def for_cell(cell: str, by_pattern: Mapping[str, T], default: T) -> T:
    """The value of the first pattern (fnmatch, case-sensitive) that ``cell`` matches, else ``default``."""
    return next((value for pattern, value in by_pattern.items() if fnmatchcase(cell, pattern)), default)
