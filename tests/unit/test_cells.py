"""Bounded per-cell state: ``CellMap`` (cap, idle expiry) and the recorder's trial expiry."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from schemas.messages import TrackerFrame, TrialInfo
from services.recorder.core import RecorderCore
from services.runtime.cells import CellMap, for_cell

pytestmark = pytest.mark.unit


def test_for_cell_takes_the_first_matching_pattern() -> None:
    assert for_cell("std-x", {"sta-*": 1, "std-*": 2, "*": 3}, 0) == 2
    assert for_cell("q", {"sta-*": 1}, 0) == 0


def test_a_cell_beyond_the_cap_is_refused_until_one_is_idle() -> None:
    cells: CellMap[list[int]] = CellMap(max_cells=3, idle_s=10.0)
    for k, cell in enumerate("abc"):
        assert cells.admit(cell, float(k), list)
    assert not cells.admit("d", 5.0, list) and cells.refused == 1 and "d" not in cells
    assert cells.admit("a", 6.0, list)  # a held cell is always served
    assert not cells.has_room("d", 10.5) and cells.has_room("a", 10.5)
    assert not cells.admit("d", 10.5, list)  # "b" was seen at 1 s: idle only after 11 s
    assert cells.has_room("d", 12.5) and len(cells) == 3  # has_room changes nothing
    # at 12.5 s "b" (1 s) and "c" (2 s) are idle: forgotten to make room, "a" (6 s) is kept
    assert cells.admit("d", 12.5, list)
    assert sorted(cells) == ["a", "d"]
    assert [c for c, _ in cells.expire(12.5)] == ["b", "c"] and cells.expired == 2
    assert cells.expire(12.5) == []


def test_idle_cells_are_forgotten_oldest_first_with_their_values() -> None:
    cells: CellMap[str] = CellMap(max_cells=10, idle_s=5.0)
    cells.admit("a", 0.0, lambda: "A")
    cells.admit("b", 1.0, lambda: "B")
    cells.admit("a", 4.0, lambda: "never")  # touched: its value stays, its clock restarts
    assert cells["a"] == "A"
    assert cells.expire(5.5) == []
    assert cells.expire(6.5) == [("b", "B")]
    assert cells.expire(9.5) == [("a", "A")] and len(cells) == 0


def test_bad_bounds_are_refused() -> None:
    with pytest.raises(ValueError):
        CellMap(0, 1.0)
    with pytest.raises(ValueError):
        CellMap(1, 0.0)


@given(st.lists(st.tuples(st.integers(0, 50), st.floats(0, 3.0)), max_size=300), st.integers(1, 8))
def test_never_more_than_max_cells_and_no_live_cell_is_ever_dropped(
    events: list[tuple[int, float]], cap: int
) -> None:
    cells: CellMap[int] = CellMap(max_cells=cap, idle_s=2.0)
    now = 0.0
    last_seen: dict[str, float] = {}
    for n, dt in events:
        now += dt
        cell = f"c{n}"
        held_before = set(cells)
        room = cells.has_room(cell, now)
        assert set(cells) == held_before
        if cells.admit(cell, now, lambda: 0):
            assert room
            last_seen[cell] = now
        else:  # refused only when every held cell is live
            assert len(cells) == cap and all(now - last_seen[c] <= 2.0 for c in cells)
        assert len(cells) <= cap
        gone = held_before - set(cells)
        assert all(now - last_seen[c] > 2.0 for c in gone)


def _info(cell: str, phase: str, frame_seq: int) -> TrialInfo:
    return TrialInfo(
        cell=cell, seq=0 if phase == "start" else 1, stamp=0.0, frame_seq=frame_seq, phase=phase,  # type: ignore[arg-type]
        session="s", trial=0, frames=1 if phase == "end" else 0,
    )  # fmt: skip


def _frame(cell: str, seq: int) -> TrackerFrame:
    return TrackerFrame(
        cell=cell, seq=seq, frame_seq=seq, stamp=seq / 34, session="s", trial=0, hand=(0.1, 0.2, 0.3)
    )


def test_an_open_trial_without_frames_expires_and_is_freed() -> None:
    core = RecorderCore()
    core.on_trial(_info("a", "start", 0), 0.0)
    core.on_trial(_info("b", "start", 0), 0.0)
    for k in range(10):  # cell a keeps its frames coming; b sent none
        core.on_message("a", "tracker/frame", k, k, _frame("a", k), now=k * 3.0)
    assert core.expire_trials(20.0, 30.0) == []
    assert [b.start.cell for b in core.expire_trials(31.0, 30.0)] == ["b"]
    assert list(core.open) == ["a"] and core.trials_expired == 1
    assert [b.start.cell for b in core.expire_trials(27.0 + 30.5, 30.0)] == ["a"]
    assert core.open == {} and core.trials_expired == 2


def test_a_forgotten_cell_takes_its_open_trial_and_bookkeeping_with_it() -> None:
    core = RecorderCore()
    core.on_trial(_info("a", "start", 0), 0.0)
    core.on_message("a", "tracker/frame", 0, 0, _frame("a", 0), now=0.0)
    assert core.forget("a") and core.open == {} and core.answered == {} and core.trials_expired == 1
    assert not core.forget("a")


def test_the_recorder_counts_a_jump_apart_from_gaps() -> None:
    core = RecorderCore()
    core.on_trial(_info("c", "start", 0), 0.0)
    for seq in (0, 1, 2**64 - 1, 3):  # a forged huge seq, then seq 2 lost
        core.on_message("c", "tracker/frame", seq, min(seq, 3))
    core.on_trial(_info("c", "end", 3), 1.0)
    [book] = core.due("c", 9.0, 2.0, ())
    stats = RecorderCore.summary_fields(book, "tracker/frame")["streams"]["tracker/frame"]
    assert stats.seq_gaps == 1 and stats.last_seq == 3 and book.jumps() == 1
