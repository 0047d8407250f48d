"""A bundled session played out by ``hapticflow lsl-replay`` (real liblsl outlets) into the five
processes with the bridge on ``--source lsl``, as a lab runs ``make up`` against its trackers, and
the ros2 adapter beside them: LSL in, ROS 2 out, the recording as a rosbag2 bag."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from services.dataio.sessions import SESSIONS_DIR
from services.evaluation.bench_lsl import bench_lsl, play_with_command

pytestmark = pytest.mark.integration
# a bundled session with the head and the gaze, sent as a lab's devices send them: three streams
SESSION = SESSIONS_DIR / "synthetic" / "synthetic-p01.mcap"
HAPTICFLOW = [str(Path(sys.executable).with_name("hapticflow")), "lsl-replay", "--wait", "60", "--split"]
# The frames are the session's own (a 34 Hz stream passes through), so the cores decide as they do
# on the session replayed in one process; what timing may move is a decision at a frame where the
# predictor's deadline falls (none seen here): at most 1 % of frames, never a trial's last.
MIN_AGREEING = 0.99
RATE_HZ = (33.5, 34.5)  # the contract's 34 Hz, a trial's frames over its duration


def test_a_session_over_lsl_reaches_the_recorder_whole_at_34_hz_and_is_decided_as_replayed() -> None:
    result = bench_lsl(SESSION, play_with_command(HAPTICFLOW), split=True)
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
    # beside them the ros2 adapter: every payload decoded by rosbags as its topic's type, one of
    # each stream's messages for each recorded one; and the bag of the recording, read back by
    # rosbags, holds what the adapter put, topic by topic
    ros, bag, recorded = result["ros2_out"], result["rosbag2"], result["rosbag2"]["recording"]
    assert ros["undecodable"] == {} and ros["payloads"] == sum(ros["by_topic"].values())
    assert {s: ros["by_topic"][s] for s in recorded} == recorded
    assert ros["by_topic"]["joint_states"] == ros["by_topic"]["prop_pose"] == recorded["executor/state"]
    assert ros["by_topic"]["segments"] >= 1 and ros["by_topic"]["markers"] >= recorded["tracker/frame"]
    assert {t.removeprefix("/hapticflow/cell0/"): n for t, n in bag["by_topic"].items()} == ros["by_topic"]
