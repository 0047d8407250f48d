"""Where a figure came from: the command, the code and the machine, stored beside the figure."""

from __future__ import annotations

import datetime as dt
import json
import os
import platform
import shlex
import subprocess
import sys
from pathlib import Path
from typing import Any

from services.stack import REPO


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _memory_gib() -> float | None:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                return round(int(line.split()[1]) / 2**20, 1)
    except OSError:
        pass
    return None


def _git(*args: str) -> str | None:
    try:
        out = subprocess.run(["git", *args], cwd=REPO, capture_output=True, text=True, timeout=10, check=True)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip()


def _blas() -> list[dict[str, Any]]:
    from threadpoolctl import threadpool_info

    keep = ("internal_api", "version", "num_threads", "architecture")
    return [{k: pool.get(k) for k in keep} for pool in threadpool_info() if pool.get("user_api") == "blas"]


def machine() -> dict[str, Any]:
    """The facts a reader needs to compare a figure with their own machine's."""
    import numpy

    return {
        "cpu": _cpu_model(),
        "cores": os.cpu_count(),
        "memory_gib": _memory_gib(),
        "arch": platform.machine(),
        "kernel": platform.release(),
        "python": platform.python_version(),
        "numpy": numpy.__version__,
        "blas": _blas(),
        "env": {k: os.environ[k] for k in ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE") if k in os.environ},
    }


def provenance(argv: list[str] | None = None) -> dict[str, Any]:
    """The command as typed (``hapticflow …``), the commit (``+dirty`` with local changes outside
    ``results/``), when, where."""
    args = sys.argv[1:] if argv is None else argv
    # results/ is what the commands write: their own output does not make the code dirty
    status = _git("status", "--porcelain", "--untracked-files=no", "--", ".", ":(exclude)results")
    commit = _git("rev-parse", "--short=12", "HEAD")
    return {
        "command": shlex.join(["hapticflow", *args]),
        "commit": f"{commit}+dirty" if commit and status else commit,
        "date": dt.datetime.now(dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "machine": machine(),
        # other work on the machine skews timings: the 1-minute load as the figures were written
        "loadavg_1min": round(os.getloadavg()[0], 2),
    }


def write_json(result: dict[str, Any], path: Path | None) -> str:
    """The figures as JSON, with the command, commit and machine that made them under ``provenance``."""
    text = json.dumps({**result, "provenance": provenance()}, indent=2)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text + "\n")
    return text
