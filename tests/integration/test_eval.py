"""``hapticflow eval`` through the five real processes equals the cores chained in one process,
trial by trial, on a bundled session; and the report, the JSON and the figures are written."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from services.dataio.sessions import SESSIONS_DIR, SessionFile, load_session
from services.evaluation.command import run_eval

pytestmark = pytest.mark.integration

SESSION = SESSIONS_DIR / "synthetic" / "synthetic-p01.mcap"
FIELDS = ("session", "trial", "from_point", "to_point", "strategy", "executor_mode", "Td", "Tr", "Dr", "SPd",
          "SPr", "Dh", "timeline", "segments", "min_clearance_m", "fallbacks", "latency")  # fmt: skip


def test_processes_and_in_process_agree_on_every_trial(tmp_path: Path) -> None:
    out = tmp_path / "eval"
    strategies = ["STA", "STD", "STF", "STG"]
    result = run_eval([SESSION], strategies, ["complete", "preempt"], out, json_out=out / "t.json")
    assert result["differences"] == []
    assert result["agree"]
    trials = json.loads((out / "t.json").read_text())["trials"]
    assert len(trials) == 7 * 4 * 2
    stg = [t for t in trials if t["strategy"] == "STG"]  # the predictor's belief reached the selector
    assert stg and not any("no_goal_belief" in t["fallbacks"] for t in stg)
    assert any(t["timeline"] and t["timeline"][-1]["rule"] == "belief" for t in stg)
    assert all(set(FIELDS) <= set(t) for t in trials)
    assert {t["executor_mode"] for t in trials} == {"complete", "preempt"}
    assert all(t["latency"]["end_to_end"]["p50_ms"] > 0 for t in trials)  # measured by the processes
    assert sum(t["Tr"] is not None for t in trials) >= len(trials) // 2
    report = (out / "report.md").read_text()
    assert "## Table 8 (preempt)" in report and "agree on 56 of 56 trials" in report
    assert "## Speed against safety" in report and (out / "front.png").exists()
    assert (out / "table7-complete.csv").exists() and (out / "trials.csv").exists()
    assert (out / "prediction-z.png").stat().st_size > 10_000
    assert (out / "detection-sta-stb-complete.png").exists()


def _csv_session(path: Path, session: SessionFile) -> Path:
    """One reach of a bundled session as a tracker CSV without from/to columns."""
    frames = [f for f in session.frames if f.trial == 5]
    lines = ["t,hand_x,hand_y,hand_z"]
    lines += [f"{f.stamp - frames[0].stamp:.6f},{f.hand[0]},{f.hand[1]},{f.hand[2]}" for f in frames]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_a_csv_session_without_metadata_and_a_sweep_in_process(tmp_path: Path) -> None:
    """In-process only, but a whole evaluation and a sweep (~45 s): not a unit test."""
    from services.evaluation.sweep.backends import LocalBackend
    from services.evaluation.sweep.run import run_sweep

    csv_path = _csv_session(tmp_path / "reach.csv", load_session(SESSION))
    result = run_eval(
        [csv_path], ["STA"], ["complete"], tmp_path / "eval", in_process_only=True, make_figures=False
    )
    (trial,) = result["trials"]
    assert trial["session"] == "reach" and trial["to_point"] is None
    assert trial["final_from"] == "nearest_to_last_hand" and trial["final_point"] == 4  # the 3→4 reach
    assert trial["Tr"] is not None and trial["Td"] is not None
    sweep = run_sweep(
        [csv_path], ["STD"], ["complete"], ["r=0.1,0.3", "window=1.0,2.0"], tmp_path / "sweep", LocalBackend()
    ).path
    table = sweep.read_text()
    assert table.count("| STD | complete |") == 4
    assert "r=0.1 window=1.0" in table and "r=0.3 window=2.0" in table
