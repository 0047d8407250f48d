"""``hapticflow view`` on the real processes: a run's recording, and live from the router, saved
headless and read back with Rerun's own reader (tests/rerun_check.py)."""

from __future__ import annotations

import signal
import subprocess
from pathlib import Path

import pytest

from schemas import keys
from schemas.codec import decode
from schemas.messages import RobotState, TrackerFrame
from services.dataio.mcap_files import read_messages
from services.stack import HAPTICFLOW, REPO
from tests.conftest import processes, wait_until
from tests.integration.test_pipeline import short_session, trial_lines
from tests.rerun_check import column, ns

pytestmark = pytest.mark.integration


def recorded(path: Path) -> tuple[dict[int, TrackerFrame], dict[int, RobotState]]:
    frames, states = {}, {}
    for m in read_messages(path):
        if m.topic == keys.TRACKER_FRAME.key("cell0"):
            f = decode(m.payload, TrackerFrame)
            frames[ns(f.stamp)] = f
        elif m.topic == keys.EXECUTOR_STATE.key("cell0"):
            s = decode(m.payload, RobotState)
            states[ns(s.stamp)] = s
    return frames, states


def test_the_live_view_and_the_recordings_view_show_what_the_pipeline_published(
    tmp_path: Path, endpoint: str
) -> None:
    session = short_session(tmp_path / "short.mcap")
    live, recording = tmp_path / "live.rrd", tmp_path / "run.mcap"
    with processes(tmp_path) as procs:
        procs.start_pipeline(endpoint, recording)
        log = open(tmp_path / "view.log", "w")
        view = subprocess.Popen(
            [*HAPTICFLOW, "view", "--connect", endpoint, "--save", str(live)],
            cwd=REPO, stdout=log, stderr=subprocess.STDOUT,
        )  # fmt: skip
        try:
            wait_until(lambda: "following" in (tmp_path / "view.log").read_text(), 60, "the view subscribed")
            bridge = procs.start(
                "bridge", "tracker_bridge", "--connect", endpoint, "--pacing", "speedup", "--speed", "2",
                "--sessions", str(session),
            )  # fmt: skip
            assert bridge.wait(60) == 0, procs.log("bridge")
            wait_until(lambda: len(trial_lines(procs)) == 2, 30, "both trials summarised")
        finally:
            view.send_signal(signal.SIGTERM)
            try:
                assert view.wait(30) == 0, (tmp_path / "view.log").read_text()[-3000:]
            finally:
                view.kill()  # (gone already unless it hung)
                log.close()
        assert procs.stop("recorder") == 0
    frames, states = recorded(recording)
    assert len(frames) == len(states) == 2 * 102

    # the recording, viewed headless
    saved = tmp_path / "run.rrd"
    done = subprocess.run([*HAPTICFLOW, "view", "--save", str(saved), str(recording)],
                          cwd=REPO, capture_output=True, text=True, timeout=120)  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    for rrd in (live, saved):  # live: everything after it subscribed, which was before the first frame
        hands = column(rrd, "/cells/cell0/hand", "Points3D:positions")
        assert [t for t, _ in hands] == sorted(frames), rrd.name
        for t, got in hands:
            assert got[0] == pytest.approx(frames[t].hand, abs=1e-6)
        joints = column(rrd, "/cells/cell0/series/joints", "Scalars:scalars")
        assert [t for t, _ in joints] == sorted(states), rrd.name
        for t, got in joints:
            assert got == pytest.approx(states[t].joints, abs=1e-12)
        end_to_end = column(rrd, "/cells/cell0/series/latency_ms/end_to_end", "Scalars:scalars")
        assert [v[0] for _, v in end_to_end] == pytest.approx(
            [(states[t].pub_wall - states[t].frame_wall) * 1e3 for t, _ in end_to_end], abs=1e-9
        )
        assert len(end_to_end) == len(states)
        for hop in ("tracker_to_predictor", "predictor_to_selector", "selector_to_executor"):
            assert len(column(rrd, f"/cells/cell0/series/latency_ms/{hop}", "Scalars:scalars")) == len(states)
