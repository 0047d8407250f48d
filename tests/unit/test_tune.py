"""``hapticflow tune``'s pure parts: the search space, the grid of the same budget, the score, and
the search itself on a known function (no runs)."""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator, Sequence
from pathlib import Path

import pytest
from rich.console import Console

from services.evaluation.sweep.backends import Outcome
from services.evaluation.sweep.score import Objective, score
from services.evaluation.sweep.space import Choice, Span, grid, parse_space
from services.evaluation.sweep.tasks import Setting
from services.evaluation.sweep.tune import Evaluated, Source, best, best_so_far, search

pytestmark = pytest.mark.unit


def test_a_space_is_ranges_and_lists_and_a_bad_item_is_named() -> None:
    space = parse_space(["commit_p=0.5:0.9", "release_p=0.1:0.4:0.05", "alpha_on=distance,threshold"])
    assert space == [
        Span("commit_p", 0.5, 0.9, 0.01),
        Span("release_p", 0.1, 0.4, 0.05),
        Choice("alpha_on", ("distance", "threshold")),
    ]
    for bad, says in [
        ("commit=0.1:0.2", "NAME one of"),
        ("commit_p=0.9:0.5", "LO < HI"),
        ("commit_p=0.1:0.5:0", "0 < STEP"),
        ("commit_p=0.1:0.5:0.5", "STEP ≤ HI − LO"),
        ("commit_p=0.1:x", "want NAME=LO:HI"),
        ("commit_p=0.1:nan", "finite"),
    ]:
        with pytest.raises(ValueError, match=says) as caught:
            parse_space([bad])
        assert repr(bad) in str(caught.value) or "finite" in says
    with pytest.raises(ValueError, match="searched twice"):
        parse_space(["r=0.1:0.2", "r=0.3:0.4"])


def test_values_sit_on_the_steps_lattice_with_its_decimals() -> None:
    span = Span("commit_p", 0.5, 0.9, 0.05)
    assert [span.text(v) for v in (0.5, 0.5234, 0.574, 0.9, 0.93)] == ["0.50", "0.50", "0.55", "0.90", "0.90"]
    assert Span("x", 0, 10, 1).text(3.4) == "3"
    assert Span("x", 0, 1, 0.25).levels(5) == ["0.00", "0.25", "0.50", "0.75", "1.00"]
    assert Span("x", 0, 10, 2.5).levels(3) == ["0.0", "5.0", "10.0"]
    assert Span("x", 0.055, 0.1, 0.01).text(0.07) == "0.075"  # low's decimals too, on its lattice
    assert Span("x", 0, 1.1, 0.4).text(1.1) == "0.8"  # the lattice's last point, not HI
    assert span.levels(3) == ["0.50", "0.70", "0.90"] and span.levels(1) == ["0.70"]


def test_the_grid_is_the_largest_even_grid_within_the_budget() -> None:
    three = parse_space(["commit_p=0.5:0.9", "release_p=0.1:0.4", "hold_rest_p=0.2:0.8"])
    assert len(grid(three, 27)) == 27 and len(grid(three, 26)) == 8 and len(grid(three, 1)) == 1
    assert len(set(grid(three, 27))) == 27
    mixed = parse_space(["alpha_on=distance,threshold", "r=0.1:0.3"])
    settings = grid(mixed, 10)
    assert len(settings) == 10  # both choices, 5 levels of r
    assert {dict(s)["alpha_on"] for s in settings} == {"distance", "threshold"}
    assert sorted({dict(s)["r"] for s in settings}) == ["0.10", "0.15", "0.20", "0.25", "0.30"]


def test_a_trial_never_reached_counts_as_its_length() -> None:
    trials: list[dict[str, float | None]] = [
        {"Tr": 2.0, "Td": 1.0, "Dh": 0.4},
        {"Tr": None, "Td": 1.5, "Dh": 0.2},
    ]
    made = score(trials, [5.0, 9.0], Objective.TR)
    assert made is not None and made.value == pytest.approx(5.5) and made.missed == 1
    assert made.dh == pytest.approx(0.3) and made.feasible and made.loss == made.value
    dh = score(trials, [5.0, 9.0], Objective.DH, min_dh=0.35)
    assert dh is not None and dh.loss == pytest.approx(-0.3) and not dh.feasible
    assert score([], [], Objective.TR) is None


def evaluated(losses: Sequence[float | None], feasible: Sequence[bool] | None = None) -> list[Evaluated]:
    from services.evaluation.sweep.score import Score

    out = []
    for i, loss in enumerate(losses):
        ok = True if feasible is None else feasible[i]
        made = None if loss is None else Score(loss, loss, 0.4, 0.0 if ok else 0.1, 1, 0)
        out.append(Evaluated(Source.TUNE, i + 1, (("r", str(i)),), made))
    return out


def test_the_best_so_far_skips_failed_and_infeasible_settings() -> None:
    runs = evaluated([3.0, None, 1.0, 2.0, 0.5], feasible=[True, True, True, True, False])
    assert best_so_far(runs) == [3.0, 3.0, 1.0, 1.0, 1.0]
    winner = best(runs)
    assert winner is not None and winner.index == 3


def bowl(setting: Setting) -> float:
    values = dict(setting)
    return (float(values["commit_p"]) - 0.8) ** 2 + (float(values["release_p"]) - 0.2) ** 2


def test_the_search_is_seeded_stays_in_the_space_and_closes_in_on_a_bowls_bottom() -> None:
    from services.evaluation.sweep.score import Score

    space = parse_space(["commit_p=0.5:0.95", "release_p=0.05:0.45"])
    asked: list[Setting] = []

    def evaluate(source: Source, first: int, settings: Sequence[Setting], what: str) -> list[Evaluated]:
        asked.extend(settings)
        return [
            Evaluated(source, first + i, s, Score(bowl(s), bowl(s), 0.4, 0.0, 1, 0))
            for i, s in enumerate(settings)
        ]

    runs = search(evaluate, space, budget=30, batch=2, seed=3)
    first = list(asked)
    assert len(runs) == 30 and [r.index for r in runs] == list(range(1, 31))
    for s in first:
        p, q = (float(v) for _, v in s)
        assert 0.5 <= p <= 0.95 and 0.05 <= q <= 0.45
        assert all(v == f"{float(v):.2f}" for _, v in s)
    asked.clear()
    search(evaluate, space, budget=30, batch=2, seed=3)
    assert asked == first  # the same seed, the same settings
    found = best(runs)
    assert found is not None and found.score is not None
    assert math.sqrt(found.score.loss) < 0.05
    # after its 10 random start-up settings TPE asks near the bowl's bottom
    late, early = (sum(math.sqrt(bowl(s)) for s in part) / 10 for part in (first[-10:], first[:10]))
    assert late < 0.75 * early, (late, early)


def test_a_search_with_a_safety_floor_ends_on_a_feasible_setting_near_it() -> None:
    """Lower is better but Dh below 0.8 is infeasible (here Dh = commit_p): the best is the
    feasible one closest to the floor, and the sampler learns to ask there."""
    from services.evaluation.sweep.score import Score

    space = parse_space(["commit_p=0.5:0.95"])

    def evaluate(source: Source, first: int, settings: Sequence[Setting], what: str) -> list[Evaluated]:
        out = []
        for i, s in enumerate(settings):
            p = float(dict(s)["commit_p"])
            out.append(Evaluated(source, first + i, s, Score(p, p, p, 0.8 - p, 1, 0)))
        return out

    runs = search(evaluate, space, budget=30, batch=2, seed=1, min_dh=0.8)
    found = best(runs)
    assert found is not None and found.score is not None and found.score.feasible
    assert 0.8 <= found.score.value <= 0.83, found
    late = [float(dict(r.setting)["commit_p"]) for r in runs[-10:]]
    assert sum(abs(p - 0.8) < 0.1 for p in late) >= 5, late


def test_a_trial_that_ended_with_no_decision_counts_as_never_reached(tmp_path: Path) -> None:
    """A run's result lists only the trials with metrics; the score still counts every trial of
    the session, a missing one at its length (its frames and the held last frame)."""
    from services.dataio.sessions import SESSIONS_DIR, load_session
    from services.evaluation.runs import SETTLE_S
    from services.evaluation.sweep.store import ResultStore, code_version
    from services.evaluation.sweep.tasks import SweepTask, TaskResult
    from services.evaluation.sweep.tune import Evaluator, trial_durations

    session = load_session(SESSIONS_DIR / "real" / "kinesis-cc25.mcap")
    lengths = trial_durations([session], SETTLE_S)[session.path.stem]
    first, *rest = session.trials
    assert len(lengths) == len(session.trials) > 1
    frames = [f.stamp for f in session.frames if f.trial == first.trial]
    assert lengths[first.trial] == pytest.approx(max(frames) - first.stamp + SETTLE_S, abs=1e-9)

    class OneTrialBackend:
        name = "fake"

        def held(self) -> contextlib.nullcontext[None]:
            return contextlib.nullcontext()

        def run(self, tasks: Sequence[tuple[SweepTask, Path]], version: str) -> Iterator[Outcome]:
            for task, _ in tasks:
                metrics = {"Tr": 1.0, "Td": 0.5, "Dh": 0.4}
                trial = {"trial": first.trial, "from_point": 0, "to_point": 1, "metrics": metrics}
                yield task, TaskResult([trial], len(rest), 0.1, code_version())

    evaluate = Evaluator(
        [session], "STG", "complete", OneTrialBackend(), ResultStore(tmp_path), Objective.TR, None, True,
        Console(quiet=True),
    )  # fmt: skip
    [made] = evaluate(Source.TUNE, 1, [(("commit_p", "0.70"),)], "test")
    assert made.score is not None and made.score.trials == len(session.trials)
    assert made.score.missed == len(rest)
    assert made.score.value == pytest.approx(
        (1.0 + sum(lengths[t.trial] for t in rest)) / len(session.trials)
    )
