"""The evaluation's pieces: replay plans, the settle tail, per-cell settings, tables, sweeps."""

from __future__ import annotations

from pathlib import Path

import pytest

from schemas.messages import TrackerFrame, TrialInfo
from services.dataio.sessions import (
    FRAME_PERIOD_S,
    SESSIONS_DIR,
    SessionFile,
    load_session,
    trial_events,
)
from services.evaluation.report import TABLES, improvements, table_rows
from services.evaluation.runs import build_plan, cell_name, service_args
from services.evaluation.sweep.run import parse_sweep
from services.runtime.cells import for_cell
from services.selector.settings import SelectorSettings
from services.tracker_bridge.plan import PlanRun, ReplayPlan, interleave

pytestmark = pytest.mark.unit

SESSION = SESSIONS_DIR / "synthetic" / "synthetic-p01.mcap"


@pytest.fixture(scope="module")
def session() -> SessionFile:
    return load_session(SESSION)


def test_settle_tail_holds_the_last_frame(session: SessionFile) -> None:
    plain = trial_events(session, 2)
    held = trial_events(session, 2, settle_s=1.0)
    frames = [e.message for e in held if isinstance(e.message, TrackerFrame)]
    tail = frames[len(plain) - 2 :]
    assert len(tail) == 34
    last = frames[len(plain) - 3]
    assert all(f.hand == last.hand for f in tail)
    assert [round(f.stamp - last.stamp, 9) for f in tail[:3]] == [
        round(k * FRAME_PERIOD_S, 9) for k in (1, 2, 3)
    ]
    assert all(f.hand_velocity in (None, (0.0, 0.0, 0.0)) for f in tail)
    assert isinstance(held[0].message, TrialInfo) and held[0].message.phase == "start"
    assert isinstance(held[-1].message, TrialInfo) and held[-1].message.phase == "end"
    with pytest.raises(ValueError, match="no complete trial 99"):
        trial_events(session, 99)


def test_interleave_runs_lanes_side_by_side(session: SessionFile) -> None:
    runs = [PlanRun(cell=f"c{i}", session=SESSION, trial=i) for i in range(3)]
    plan = ReplayPlan(settle_s=0.0, lanes=2, runs=runs)
    order = [cell for cell, _ in interleave(plan, {SESSION: session})]
    first = order.index("c2")
    assert set(order[:first]) == {"c0", "c1"}  # two lanes until one run ends
    assert order[:4] == ["c0", "c1", "c0", "c1"]
    by_cell: dict[str, list[int]] = {}
    for cell, out in interleave(plan, {SESSION: session}):
        if isinstance(out.message, TrackerFrame):
            by_cell.setdefault(cell, []).append(out.message.seq)
            assert out.message.cell == cell
    assert all(seqs == list(range(len(seqs))) for seqs in by_cell.values())  # each cell from seq 0


def test_plan_cells_must_be_distinct(session: SessionFile) -> None:
    runs = [PlanRun(cell="same", session=SESSION, trial=0), PlanRun(cell="same", session=SESSION, trial=1)]
    with pytest.raises(ValueError, match="repeated: \\['same'\\]"):
        list(interleave(ReplayPlan(runs=runs), {SESSION: session}))


def test_build_plan_and_per_cell_settings(session: SessionFile) -> None:
    plan = build_plan([session], ["STA", "STD"], ["complete", "preempt"])
    assert len(plan.runs) == len(session.trials) * 4
    assert plan.runs[0].cell == cell_name("STA", "complete", 0, 0) == "sta-complete-s0-t0"
    args = service_args(["STA", "STD"], ["complete", "preempt"])
    from services.runtime.settings import parse_settings

    selector = parse_settings(SelectorSettings, list(args.selector))
    assert selector.deadline_ms == 0
    assert selector.strategy_of("std-preempt-s0-t3") == "STD"
    assert selector.strategy_of("sta-complete-s0-t3") == "STA"
    assert for_cell("std-preempt-s0-t3", {"*-preempt-*": "preempt"}, "complete") == "preempt"
    with pytest.raises(ValueError, match="unknown strategies or modes \\['STZ'\\]"):
        build_plan([session], ["STZ"], ["complete"])
    with pytest.raises(ValueError, match="unknown strategies \\{'x': 'STZ'\\}"):
        parse_settings(SelectorSettings, ["--cell-strategies", "x=STZ"])


def _trial(strategy: str, trial: int, **metrics: float | None) -> dict[str, object]:
    base: dict[str, object] = dict.fromkeys(("Td", "Tr", "Dr", "SPd", "SPr", "Dh"), 1.0)
    return {"session": "s", "trial": trial, "from_point": 2, "to_point": 11, "strategy": strategy,
            "executor_mode": "complete", **base, **metrics}  # fmt: skip


def test_tables_bold_the_best_and_mark_missing() -> None:
    trials = [
        _trial("STA", 0, Tr=10.0),
        _trial("STA", 1, Tr=12.0),
        _trial("STB", 0, Tr=9.0),
        _trial("STB", 1, Tr=None),
    ]
    spec = next(t for t in TABLES if t.number == 7)
    rows = table_rows(trials, spec, "complete")
    assert rows[0] == ["ST", "trials", "Td", "Tr", "Dr"]
    sta, stb = rows[1], rows[2]
    assert sta[3] == "11.00 (1.41)"
    assert stb[3] == "**9.00 (0.00) †1**"
    assert sta[2] == "1.00 (0.00)"  # a tie: nobody bold
    (robot_time, *_rest) = improvements(trials, "complete")
    assert robot_time["measured"] == pytest.approx(9.0 / 10.0 - 1)  # paired trials only
    assert robot_time["trials"] == 1


def test_parse_sweep() -> None:
    grid = parse_sweep(["r=0.1,0.2", "window=1.0,2.0"])
    assert grid == [
        {"r": "0.1", "window": "1.0"},
        {"r": "0.1", "window": "2.0"},
        {"r": "0.2", "window": "1.0"},
        {"r": "0.2", "window": "2.0"},
    ]
    with pytest.raises(ValueError, match="bad sweep item 'speed=1'"):
        parse_sweep(["speed=1"])


def test_plan_file_round_trip(tmp_path: Path, session: SessionFile) -> None:
    from services.evaluation.runs import write_plan

    plan = build_plan([session], ["STA"], ["complete"])
    path = write_plan(plan, tmp_path / "plan.json")
    assert ReplayPlan.model_validate_json(path.read_text()) == plan


def test_two_evaluations_compare_trial_by_trial_on_every_field_but_latency() -> None:
    from services.evaluation.command import compare_trials

    trial = {"session": "s", "trial": 0, "strategy": "STA", "executor_mode": "complete", "Tr": 9.5,
             "latency": {"end_to_end": 1.0}}  # fmt: skip
    other = {**trial, "trial": 1}
    assert compare_trials([trial, other], [{**other, "latency": {}}, {**trial, "latency": {}}]) == []
    differ = compare_trials([trial, other], [{**trial, "Tr": 9.6}])
    assert differ == [
        "('s', 1, 'STA', 'complete'): only in the first",
        "('s', 0, 'STA', 'complete'): Tr 9.5 vs 9.6",
    ]
