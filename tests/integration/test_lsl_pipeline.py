"""A bundled session played out by ``hapticflow lsl-replay`` (real liblsl outlets) into the five
processes with the bridge on ``--source lsl``, as a lab runs ``make up`` against its trackers."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from services.dataio.sessions import SESSIONS_DIR
from services.evaluation.bench_lsl import bench_lsl, play_with_command

pytestmark = pytest.mark.integration
SESSION = SESSIONS_DIR / "real" / "kinesis-cc25.mcap"
HAPTICFLOW = [str(Path(sys.executable).with_name("hapticflow")), "lsl-replay", "--wait", "60"]
# The frames are the session's own (a 34 Hz stream passes through), so the cores decide as they do
# on the session replayed in one process; what timing may move is a decision at a frame where the
# predictor's deadline falls (none seen here): at most 1 % of frames, never a trial's last.
MIN_AGREEING = 0.99
RATE_HZ = (33.5, 34.5)  # the contract's 34 Hz, a trial's frames over its duration


def test_a_session_over_lsl_reaches_the_recorder_whole_at_34_hz_and_is_decided_as_replayed() -> None:
    result = bench_lsl(SESSION, play_with_command(HAPTICFLOW))
    print(f"\nLSL: latency {result['latency_ms']}, decisions {result['decisions']['frames_agreeing']:.4f}")
    assert result["frames_recorded"] == result["frames_in_session"]
    assert result["trials_recorded"] == list(range(result["trials_in_session"]))
    for trial, (frames, announced) in result["trial_frames"].items():
        assert frames == announced == result["session_trial_frames"][trial], trial
        assert RATE_HZ[0] <= result["frame_rate_hz"][trial] <= RATE_HZ[1], result["frame_rate_hz"]
    assert result["rejected"] == {}
    decisions = result["decisions"]
    assert decisions["trials"] == result["trials_in_session"]
    assert decisions["frames_agreeing"] >= MIN_AGREEING and decisions["finals_equal"] == decisions["trials"]
    assert result["latency_ms"]["n"] == result["frames_in_session"]
