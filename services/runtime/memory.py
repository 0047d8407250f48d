"""Giving freed memory back to the system after a wildcard service forgets what it held."""

from __future__ import annotations

import ctypes


def return_freed_memory() -> None:
    """Give the memory freed by forgotten state back to the system (glibc's ``malloc_trim``):
    glibc keeps freed chunks mapped, so a service that let go of many cells (or the executor its
    pybullet worlds: ~28 MB each, 40 made, released and made again stayed at 1.2 GB until
    trimmed, 50 MB after) would look as large as at its peak. Call it once after releasing a
    batch; elsewhere than glibc a no-op."""
    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return
    libc.malloc_trim(0)
