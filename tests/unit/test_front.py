"""The (Tr, Dh) front: means per strategy and mode, and who is both faster and safer."""

from __future__ import annotations

from pathlib import Path

import pytest

from services.evaluation.front import dominating, front_figure, front_points

pytestmark = pytest.mark.unit


def rows(strategy: str, mode: str, tr: list[float | None], dh: list[float]) -> list[dict[str, object]]:
    return [
        {"strategy": strategy, "executor_mode": mode, "Tr": t, "Dh": d} for t, d in zip(tr, dh, strict=True)
    ]


TRIALS = [
    *rows("STA", "complete", [10.0, 12.0], [0.40, 0.42]),  # 11.0, 0.41
    *rows("STC", "complete", [9.0, None], [0.50, 0.46]),  # 9.0 (one never arrived), 0.48
    *rows("STG", "complete", [9.5, 9.5], [0.45, 0.45]),
    *rows("STD", "preempt", [8.0], [0.60]),  # another mode: not compared
]


def test_means_leave_out_trials_that_never_arrived() -> None:
    by = {(p.strategy, p.mode): p for p in front_points(TRIALS)}
    assert by[("STA", "complete")].tr == pytest.approx(11.0) and by[("STA", "complete")].dh == pytest.approx(
        0.41
    )
    assert by[("STC", "complete")].tr == pytest.approx(9.0)


def test_a_paper_strategy_both_faster_and_safer_dominates(tmp_path: Path) -> None:
    points = front_points(TRIALS)
    assert [p.strategy for p in dominating(points, "STG", "complete")] == ["STC"]
    assert dominating(points, "STC", "complete") == []
    assert front_figure(points, tmp_path / "front.png").stat().st_size > 0
