"""``hapticflow bench view``: the live view beside the five processes at real time, and what it costs.

The pipeline runs twice as ``make up`` runs it (executor on the wall clock; the selector on
``strategy``, the predictor's goal belief on where the strategy reads it), for ``seconds`` each at
real time: first alone, then with ``hapticflow view --connect --save`` following it as a user
would, from before the first frame. Reported: per-hop latency both ways (the view's cost to the
pipeline on this machine's cores), the frames published, the messages recorded and the messages
the view showed (every one, if it kept up), the view's CPU seconds per minute and peak memory, the
saved view's MB per minute; and, given ``screenshot``, a frame of it at ``at_s`` from a headless
Rerun viewer (``services/viewer/picture.py``).
"""

from __future__ import annotations

import re
import signal
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any

from services.evaluation.bench_live import default_session, read_run, wait_alive
from services.evaluation.procstat import cpu_seconds, peak_rss_mb
from services.runtime import Node, ServiceSettings
from services.selector.core import NEEDS_BELIEF
from services.stack import HAPTICFLOW, REPO, Stack, free_endpoint

SHOWN = re.compile(r"(\d+) messages shown")


def _wait_for(path: Path, text: str, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while text not in path.read_text(errors="replace"):
        if time.monotonic() > deadline:
            raise TimeoutError(f"no '{text}' in {path} after {timeout:.0f} s:\n{path.read_text()[-2000:]}")
        time.sleep(0.1)


def _run(seconds: float, strategy: str, session: Path, out: Path, with_view: bool) -> dict[str, Any]:
    with Stack(out / "logs") as stack:
        endpoint, recording, saved = free_endpoint(), out / "run.mcap", out / "view.rrd"
        connect = ("--connect", endpoint)
        belief = ("--goal-belief",) if strategy in NEEDS_BELIEF else ()
        stack.start("router", "router", "--listen", endpoint)
        stack.start("predictor", "predictor", *connect, *belief)
        stack.start("selector", "selector", *connect, "--strategy", strategy)
        stack.start("executor", "executor", *connect, "--clock", "wall")
        stack.start("recorder", "recorder", *connect, "--out-file", str(recording))
        view_log = out / "logs" / "view.log"
        view = None
        if with_view:
            with open(view_log, "wb") as log:
                view = subprocess.Popen(
                    [*HAPTICFLOW, "view", "--connect", endpoint, "--save", str(saved)],
                    cwd=REPO,
                    stdout=log,
                    stderr=subprocess.STDOUT,
                )
        try:
            with Node("bench_view", ServiceSettings(cell="cell0", connect=[endpoint])) as node:
                wait_alive(node, "cell0", set())  # both runs start with the services ready
            if view is not None:
                _wait_for(view_log, "following", 60)
            cpu_before = (cpu_seconds(view.pid) or 0.0) if view is not None else 0.0
            bridge = stack.start(
                "bridge", "tracker_bridge", *connect, "--pacing", "realtime", "--sessions", str(session)
            )
            started = time.monotonic()
            while time.monotonic() - started < seconds and bridge.poll() is None:
                time.sleep(0.5)
            if bridge.poll() not in (None, 0):
                raise RuntimeError(f"the bridge stopped:\n{stack.log('bridge')[-2000:]}")
            ran_s = time.monotonic() - started
            stack.stop("bridge")
            time.sleep(1.0)  # the last frames' answers reach the view and the recorder
            if view is not None:
                view_cpu_s = (cpu_seconds(view.pid) or 0.0) - cpu_before
                view_peak_mb = peak_rss_mb(view.pid)
        finally:
            if view is not None:
                view.send_signal(signal.SIGTERM)
                try:
                    code = view.wait(60)
                except subprocess.TimeoutExpired:
                    view.kill()
                    raise
        stack.stop("recorder")
    run = read_run(recording)
    result: dict[str, Any] = {
        "seconds": round(ran_s, 2),
        "frames": run.frames,
        "messages_recorded": run.stored,
    }
    if view is not None:
        if code != 0:
            raise RuntimeError(f"the view exited with {code}:\n{view_log.read_text()[-2000:]}")
        shown = SHOWN.search(view_log.read_text())
        per_min = ran_s / 60.0
        result.update(
            messages_shown=int(shown.group(1)) if shown else None,
            view_cpu_s_per_min=view_cpu_s / per_min,
            view_peak_rss_mb=view_peak_mb,
            view_mb_per_min=saved.stat().st_size / 1e6 / per_min,
        )
    return {**result, "hops": run.hops()}


def bench_view(
    seconds: float,
    strategy: str = "STG",
    session: Path | None = None,
    screenshot: Path | None = None,
    at_s: float = 0.0,
    keep: Path | None = None,
) -> dict[str, Any]:
    with tempfile.TemporaryDirectory(prefix="hapticflow-view-") as tmp:
        out = keep or Path(tmp)
        session = session or default_session()
        alone = _run(seconds, strategy, session, out / "alone", with_view=False)
        viewed = _run(seconds, strategy, session, out / "viewed", with_view=True)
        result: dict[str, Any] = {"strategy": strategy, "without_view": alone, "with_view": viewed}
        if screenshot is not None:
            from services.viewer.picture import screenshot as take

            result["screenshot"] = {
                "png": str(take(out / "viewed" / "view.rrd", screenshot, at_s)),
                "at_s": at_s,
            }
        return result
