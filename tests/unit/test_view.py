"""``hapticflow view``: what it saves headless is read back with Rerun's own reader (tests/rerun_check.py)."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest
import rerun as rr

from schemas.messages import HandPrediction, Message, RobotState, TargetDecision, TrackerFrame
from schemas.scene import load_scene
from services.dataio.samples import TrackerSample
from services.dataio.sessions import SESSIONS_DIR, TrialRecord, load_session, write_session
from services.evaluation.chain import ServiceArgs
from services.evaluation.inprocess import session_messages
from services.stack import HAPTICFLOW, REPO
from services.viewer.draw import NOT_REACHING_BAR
from services.viewer.hops import HOPS, Hops
from services.viewer.view import View
from tests.rerun_check import blueprint_names, column, entity_paths, ns
from tests.unit.test_codec import EXAMPLES

pytestmark = pytest.mark.unit
REAL = SESSIONS_DIR / "real" / "kinesis-cc25.mcap"


def short_session(path: Path) -> Path:
    """Two 2 s trials cut from the real session."""
    frames = load_session(REAL).frames
    trials = [
        TrialRecord([TrackerSample(t=f.stamp, hand=f.hand) for f in frames[start : start + 68]], a, b, "test")
        for start, (a, b) in ((0, (2, 11)), (400, (5, 18)))
    ]
    return write_session(path, "short", trials)


def test_a_bare_session_saved_headless_has_the_joints_and_the_hand_of_every_frame(tmp_path: Path) -> None:
    session = short_session(tmp_path / "short.mcap")
    saved = tmp_path / "view.rrd"
    done = subprocess.run(
        [*HAPTICFLOW, "view", "--save", str(saved), "--strategy", "STG", str(session)],
        cwd=REPO, capture_output=True, text=True, timeout=240,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    frames = load_session(session).frames
    hands = column(saved, "/cells/cell0/hand", "Points3D:positions")
    assert [t for t, _ in hands] == [ns(f.stamp) for f in frames]
    for (_, got), frame in zip(hands, frames, strict=True):
        assert got[0] == pytest.approx(frame.hand, abs=1e-6)  # stored as float32
    # the joints of every robot state the cores publish: one per frame, as the services do
    published = list(
        session_messages(session, ServiceArgs.for_strategies({"STG"}, selector=("--strategy", "STG")))
    )
    states = [m for m in published if isinstance(m, RobotState)]
    joints = column(saved, "/cells/cell0/series/joints", "Scalars:scalars")
    assert len(joints) == len(states) == len(frames)
    for (t, got), state in zip(joints, states, strict=True):
        assert t == ns(state.stamp)
        assert state.joints is not None and got == pytest.approx(state.joints, abs=1e-12)
    # each joint's transform too (the URDF's link posed), and the belief STG reads
    assert len(column(saved, "/cells/cell0/ur5/joints/elbow", "Transform3D:quaternion")) == len(states)
    beliefs = {ns(m.stamp): m.goal for m in published if isinstance(m, HandPrediction) and m.goal is not None}
    bars = column(saved, "/cells/cell0/belief/bars", "BarChart:values")
    ids = column(saved, "/cells/cell0/belief/bars", "BarChart:abscissa")
    assert [t for t, _ in bars] == sorted(beliefs)
    for (t, values), (_, abscissa) in zip(bars, ids, strict=True):
        goal = beliefs[t]
        assert abscissa[0]["buffer"] == [NOT_REACHING_BAR, *goal.points]
        assert values[0]["buffer"] == pytest.approx([goal.not_reaching, *goal.probabilities], abs=1e-12)


def frame(cell: str, k: int) -> TrackerFrame:
    return TrackerFrame(
        cell=cell, seq=k, stamp=k / 34, frame_seq=k, session="s", trial=0, hand=(0.1 * k, 0.0, 0.2)
    )


def test_every_cell_gets_its_own_tree_and_tab(tmp_path: Path) -> None:
    saved = tmp_path / "cells.rrd"
    rec = rr.RecordingStream("hapticflow-test")
    rec.save(saved)
    view = View(rec, load_scene(), tmp_path)
    for k in range(3):
        for cell in ("left", "right"):
            view.show(frame(cell, k))
    rec.flush()
    rec.disconnect()
    paths = entity_paths(saved)
    for cell in ("left", "right"):
        assert {f"/cells/{cell}/hand", f"/cells/{cell}/points/safe", f"/cells/{cell}/human"} <= paths
        assert any(p.startswith(f"/cells/{cell}/ur5/") for p in paths)
        assert [
            v[0][0] for _, v in column(saved, f"/cells/{cell}/hand", "Points3D:positions")
        ] == pytest.approx([0.0, 0.1, 0.2], abs=1e-6)
    assert view.cells == ["left", "right"]
    assert {"left", "right", "left: 3D", "right: 3D"} <= blueprint_names(saved)  # a tab each


def test_every_hop_is_counted_once_whichever_end_comes_first() -> None:
    """A subscriber can get a decision before the prediction it was made from (they travel on
    different keys: a real run's recording had one); each hop is still counted, once, with the
    same seconds as in publication order."""

    def example(kind: type[Message]) -> Message:
        return next(e for e in EXAMPLES if isinstance(e, kind))

    def at(kind: type[Message], recv_wall: float, pub_wall: float) -> Message:
        walls = {"frame_wall": 100.0, "recv_wall": recv_wall, "pub_wall": pub_wall}
        return example(kind).model_copy(update=walls)

    prediction = at(HandPrediction, 100.001, 100.002)
    decision = at(TargetDecision, 100.0025, 100.004)
    state = at(RobotState, 100.0045, 100.007)
    expected = {
        "tracker_to_predictor": 0.001,
        "predictor_to_selector": 0.002,
        "selector_to_executor": 0.0005,
        "end_to_end": 0.007,
    }
    orders = ((prediction, decision, state), (decision, prediction, state), (state, decision, prediction))
    for order in orders:
        hops = Hops()
        done = [hop for m in order for hop in hops.add(m)]
        assert sorted(h for h, _ in done) == sorted(HOPS), order
        assert dict(done) == pytest.approx(expected, abs=1e-9), [type(m).__name__ for m in order]
