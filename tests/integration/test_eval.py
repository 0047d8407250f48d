"""``hapticflow eval`` through the five real processes equals the cores chained in one process,
trial by trial, on a bundled session; and the report, the JSON and the figures are written."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from services.evaluation.command import run_eval
from services.tracker_bridge.sessions import SESSIONS_DIR

pytestmark = pytest.mark.integration

SESSION = SESSIONS_DIR / "synthetic" / "synthetic-p01.mcap"
FIELDS = ("session", "trial", "from_point", "to_point", "strategy", "executor_mode", "Td", "Tr", "Dr", "SPd",
          "SPr", "Dh", "timeline", "segments", "min_clearance_m", "fallbacks", "latency")  # fmt: skip


def test_processes_and_in_process_agree_on_every_trial(tmp_path: Path) -> None:
    out = tmp_path / "eval"
    result = run_eval([SESSION], ["STA", "STD", "STF"], ["complete", "preempt"], out, json_out=out / "t.json")
    assert result["differences"] == []
    assert result["agree"]
    trials = json.loads((out / "t.json").read_text())["trials"]
    assert len(trials) == 7 * 3 * 2
    assert all(set(FIELDS) <= set(t) for t in trials)
    assert {t["executor_mode"] for t in trials} == {"complete", "preempt"}
    assert all(t["latency"]["end_to_end"]["p50_ms"] > 0 for t in trials)  # measured by the processes
    assert sum(t["Tr"] is not None for t in trials) >= len(trials) // 2
    report = (out / "report.md").read_text()
    assert "## Table 8 (preempt)" in report and "agree on 42 of 42 trials" in report
    assert (out / "table7-complete.csv").exists() and (out / "trials.csv").exists()
    assert (out / "prediction-z.png").stat().st_size > 10_000
    assert (out / "detection-sta-stb-complete.png").exists()
