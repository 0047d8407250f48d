"""Sessions: replay renumbering, the CSV and reach importers' reports, the motion model."""

from __future__ import annotations

import math
from itertools import pairwise
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from schemas.codec import decode, encode
from schemas.keys import parse_key
from schemas.messages import TrackerFrame, TrialInfo
from schemas.scene import load_scene
from services.dataio.bundle import generate_bundle
from services.dataio.importer import read_assembly, read_kinesis, read_tracker_csv
from services.dataio.mcap_files import McapRecording, read_messages, read_metadata
from services.dataio.samples import SessionEvent
from services.dataio.sessions import SESSIONS_DIR, bundled_sessions, load_session, write_session
from services.dataio.synthetic import TRAJECTORIES, reach_duration, synth_sessions
from services.tracker_bridge.core import Pacer, Replay
from tests.approx import first_difference, text_difference
from tests.conftest import SHARED_DATA

pytestmark = pytest.mark.unit
SCENE = load_scene()


def test_bundle_has_the_seven_trajectories_for_every_participant() -> None:
    paths = bundled_sessions()
    assert len(paths) >= 5
    for path in paths:
        session = load_session(path)
        routes = [(t.from_point, t.to_point) for t in session.trials]
        assert routes == list(TRAJECTORIES), path
        frames = session.frames
        assert [f.seq for f in frames] == list(range(len(frames)))
        assert all(b.stamp > a.stamp for a, b in pairwise(frames))


def _decoded(path: Path) -> list[tuple[str, float, dict[str, Any]]]:
    """Each message of an MCAP as (topic, log time in s, decoded fields), in file order."""
    out = []
    for m in read_messages(path):
        model = parse_key(m.topic).model
        assert model is not None, f"{path}: unknown topic {m.topic}"
        out.append((m.topic, m.log_time_ns * 1e-9, decode(m.payload, model).model_dump(mode="json")))
    return out


def test_generator_reproduces_the_bundled_files(tmp_path: Path) -> None:
    """Regenerated values equal the bundled ones to 1e-9 (bytes differ between CPUs, see tests/approx)."""
    written = generate_bundle(tmp_path)
    bundled_files = bundled_sessions("synthetic/*.mcap") + bundled_sessions("real/*.mcap")
    assert {p.relative_to(tmp_path) for p in written} >= {p.relative_to(SESSIONS_DIR) for p in bundled_files}
    for path in written:
        bundled = SESSIONS_DIR / path.relative_to(tmp_path)
        if path.suffix == ".mcap":
            assert read_metadata(path) == read_metadata(bundled), bundled
            found = first_difference(_decoded(path), _decoded(bundled))
        else:
            found = text_difference(path.read_text(), bundled.read_text())
        assert found is None, f"{bundled} differs from a regeneration at {found}"


def test_regeneration_check_sees_a_changed_value(tmp_path: Path) -> None:
    """The tolerance of the check above is far below any change a generator could make."""
    bundled = bundled_sessions("synthetic/*.mcap")[0]
    session = load_session(bundled)
    frames = session.frames
    frame = frames[len(frames) // 2]
    moved = frame.model_copy(update={"hand": (frame.hand[0] + 1e-6, *frame.hand[1:])})
    events = [SessionEvent(moved, encode(moved)) if e.message is frame else e for e in session.events]
    rewritten = tmp_path / "moved.mcap"
    recording = McapRecording(rewritten)
    for event, m in zip(events, read_messages(bundled), strict=True):
        recording.write(m.topic, event.message, m.log_time_ns)
    recording.close()
    found = first_difference(_decoded(rewritten), _decoded(bundled))
    assert found is not None and ".hand[0]" in found, found
    assert first_difference(_decoded(bundled), _decoded(bundled)) is None


def test_replay_first_pass_is_the_stored_bytes_and_loops_stay_monotonic() -> None:
    session = load_session(bundled_sessions()[0])
    replay = Replay("cell0")
    first = list(replay.run(session.events))
    assert all(o.payload == e.payload for o, e in zip(first, session.events, strict=True))
    second = list(replay.run(session.events))
    frames = [o.message for o in first + second if isinstance(o.message, TrackerFrame)]
    assert [f.seq for f in frames] == list(range(len(frames)))
    assert all(b.stamp > a.stamp for a, b in pairwise(frames))
    ends = [o.message for o in second if isinstance(o.message, TrialInfo) and o.message.phase == "end"]
    assert all(e.frames > 0 for e in ends)


def test_replay_into_another_cell_renames_every_message() -> None:
    session = load_session(bundled_sessions()[0])
    out = list(Replay("cellX").run(session.events[:5]))
    assert all(o.message.cell == "cellX" and o.payload is None for o in out)


def test_pacer_scales_session_time() -> None:
    pacer = Pacer(speed=4.0)
    assert pacer.due_wall(10.0, 100.0) == 100.0
    assert pacer.due_wall(12.0, 100.3) == pytest.approx(100.5)


def test_csv_import_reports_every_dropped_row(tmp_path: Path) -> None:
    csv = tmp_path / "reach.csv"
    csv.write_text(
        "t,hand_x,hand_y,hand_z,gaze_x,gaze_y,gaze_z,extra\n"
        "0.00,0.1,0.2,0.3,1,0,0,x\n"
        "0.03,0.1,0.2,0.3,2,0,0,x\n"  # gaze not unit: normalised
        "0.06,,0.2,0.3,1,0,0,x\n"  # dropout
        "0.09,nan,0.2,0.3,,,,x\n"  # dropout
        "0.02,0.1,0.2,0.3,,,,x\n"  # time backwards
        "0.12,abc,0.2,0.3,,,,x\n"  # not a number
        "0.15,0.1,0.2,0.3,,,,x\n"
    )
    trials, report = read_tracker_csv(csv)
    assert report.rows == 7 and report.accepted == 3 and report.dropped == 4
    reasons = [(p.row, p.reason) for p in report.problems]
    assert (3, "gaze not of unit length") in reasons
    assert (4, "tracker dropout (empty or NaN)") in reasons and (
        5,
        "tracker dropout (empty or NaN)",
    ) in reasons
    assert any(r == 6 and "backwards" in why for r, why in reasons)
    assert (7, "not a number") in reasons
    assert "columns ignored: ['extra']" in report.notes
    [trial] = trials
    assert [s.t for s in trial.samples] == [0.0, 0.03, 0.15]
    assert trial.samples[1].gaze_direction == (1.0, 0.0, 0.0)
    out = write_session(tmp_path / "reach.mcap", "reach", trials)
    assert len(load_session(out).frames) == 3


def test_csv_without_hand_columns_is_refused(tmp_path: Path) -> None:
    csv = tmp_path / "bad.csv"
    csv.write_text("time,x,y,z\n0,1,2,3\n")
    with pytest.raises(ValueError, match="missing required columns"):
        read_tracker_csv(csv)


def test_kinesis_bundled_source_report() -> None:
    trials, report = read_kinesis(SESSIONS_DIR / "sources" / "kinesis" / "rtgData.txt")
    assert len(trials) == 45
    assert report.by_reason["marker occluded"] == 775
    report.check_accounting()


needs_shared = pytest.mark.skipif(not SHARED_DATA.exists(), reason=f"shared data not at {SHARED_DATA}")


@needs_shared
def test_kinesis_bad_file_is_refused_without_a_time_base_then_reported() -> None:
    path = SHARED_DATA / "reach" / "kinesis" / "rtgData_bad.txt"
    with pytest.raises(ValueError, match="no frameN column"):
        read_kinesis(path)
    trials, report = read_kinesis(path, rate_hz=85.0)
    assert any("non-standard order" in n for n in report.notes)
    assert report.by_reason["isolated first sample (stale from the previous trial)"] == 59
    assert report.accepted + report.dropped == report.rows == 29807
    assert len(trials) == 60


@needs_shared
def test_assembly_nans_are_reported_row_by_row() -> None:
    trial, report = read_assembly(
        SHARED_DATA / "reach" / "human_assembly" / "Task3" / "Human2" / "trial2.txt"
    )
    assert [(p.row, p.reason) for p in report.problems] == [
        (212, "tracker dropout (NaN)"),
        (213, "tracker dropout (NaN)"),
    ]
    assert not np.isnan(trial.xyz).any() and len(trial.t) == 1205


def test_motion_model_is_human() -> None:
    sessions = synth_sessions(SCENE, seed=1, participants=2)
    for trials in sessions.values():
        for trial in trials:
            t = np.array([s.t for s in trial.samples])
            x = np.array([s.hand for s in trial.samples])
            speed = np.linalg.norm(np.diff(x, axis=0), axis=1) / np.diff(t)
            assert trial.from_point is not None and trial.to_point is not None  # synthetic: both known
            a, b = SCENE.point(trial.from_point).position, SCENE.point(trial.to_point).position
            assert 0.3 < speed.max() < 2.5
            assert math.dist(x[0], a) < 0.01 and math.dist(x[-1], b) < 0.02
            assert t[0] == 0 and np.all(np.diff(t) > 0.02)
            # eye-hand coordination: gaze is on the target before the hand arrives
            gaze_to_target = [
                i
                for i, s in enumerate(trial.samples)
                if s.gaze_direction and _angle_to(s, b) < math.radians(5)
            ]
            hand_there = int(np.argmax(np.linalg.norm(x - np.array(b), axis=1) < 0.02))
            assert gaze_to_target and t[hand_there] - t[gaze_to_target[0]] > 0.2


def _angle_to(sample: object, target: tuple[float, float, float]) -> float:
    head = np.array(sample.head_position)  # type: ignore[attr-defined]
    want = np.array(target) - head
    g = np.array(sample.gaze_direction)  # type: ignore[attr-defined]
    return float(np.arccos(np.clip(g @ want / np.linalg.norm(want), -1, 1)))


def test_reach_duration_law() -> None:
    assert reach_duration(1.2, 1.0) == pytest.approx(1.5)
