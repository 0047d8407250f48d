"""Comparing regenerated floating-point data: decoded values within a stated tolerance.

Bytes of a regeneration depend on the machine (libm and SIMD paths differ in the last bit between
CPUs, and a compressed chunk changes with any bit), so a regeneration is compared value by value:
integers, strings and structure exactly, floats to ``rel``/``abs``. The first difference is named
by its path.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from typing import Any

# 1e-9 is ~10⁶ ulps at these magnitudes: far above what a CPU changes, far below any modelled effect
REL_TOL = 1e-9
ABS_TOL = 1e-12
NUMBER = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?")


def first_difference(
    a: Any, b: Any, path: str = "", rel: float = REL_TOL, abs_: float = ABS_TOL
) -> str | None:
    """Where ``a`` and ``b`` differ beyond the tolerance (``None`` when they agree)."""
    if isinstance(a, float) or isinstance(b, float):
        if isinstance(a, int | float) and isinstance(b, int | float) and not isinstance(a, bool):
            if math.isclose(a, b, rel_tol=rel, abs_tol=abs_):
                return None
        return f"{path or '.'}: {a!r} != {b!r}"
    if isinstance(a, Mapping) and isinstance(b, Mapping):
        if set(a) != set(b):
            return f"{path or '.'}: keys {sorted(set(a) ^ set(b))} in only one"
        for key in a:
            found = first_difference(a[key], b[key], f"{path}.{key}", rel, abs_)
            if found:
                return found
        return None
    if isinstance(a, Sequence) and isinstance(b, Sequence) and not isinstance(a, str | bytes):
        if len(a) != len(b):
            return f"{path or '.'}: length {len(a)} != {len(b)}"
        for index, (x, y) in enumerate(zip(a, b, strict=True)):
            found = first_difference(x, y, f"{path}[{index}]", rel, abs_)
            if found:
                return found
        return None
    return None if a == b else f"{path or '.'}: {a!r} != {b!r}"


def text_difference(a: str, b: str, rel: float = REL_TOL) -> str | None:
    """Two reports line by line: the words exactly, the numbers in them to ``rel``."""
    lines_a, lines_b = a.splitlines(), b.splitlines()
    if len(lines_a) != len(lines_b):
        return f"{len(lines_a)} lines != {len(lines_b)}"
    for number, (x, y) in enumerate(zip(lines_a, lines_b, strict=True), start=1):
        if NUMBER.sub("#", x) != NUMBER.sub("#", y):
            return f"line {number}: {x!r} != {y!r}"
        for p, q in zip(NUMBER.findall(x), NUMBER.findall(y), strict=True):
            if not math.isclose(float(p), float(q), rel_tol=rel, abs_tol=ABS_TOL):
                return f"line {number}: {p} != {q} in {x!r}"
    return None
