"""The evaluation report: the paper's Tables 4–10 (Markdown and CSV), its relative improvements,
and figures like its Figs. 13 and 15–21 (matplotlib, PNG).

Cells are mean (sd) over trials; the best strategy of a column is bold (lowest Td, Tr, Dr;
highest SPd, SPr, Dh). A trial in which the strategy never settled on the final point (Td) or the
robot never arrived (Tr) leaves that cell out of the mean, and the count of such trials is marked
(``†n``). STG, STGS and STW (beyond the paper) are in every table. The paper's own figures sit under
each table for comparison. Those tables are over the paper's speed profile only, without ORC (the
oracle, a reference); the person's wait (Tr less the hand's arrival) comes first, per speed profile,
with ORC listed apart.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from schemas.codec import preview
from services.dataio.errors import BadFile, text_file
from services.evaluation.groups import BEYOND, PAPER_PROFILE, Trial, profile_of, strategy_order
from services.selector.core import ORACLE

LOWER_IS_BETTER = {"Td": True, "Tr": True, "Dr": True, "SPd": False, "SPr": False, "Dh": False}


@dataclass(frozen=True)
class TableSpec:
    number: int
    title: str
    strategies: tuple[str, ...]
    metrics: tuple[str, ...]
    route: tuple[int, int] | None  # only the trials of this from→to
    paper: dict[str, tuple[float, ...]]  # the paper's means, same columns


STG = ("STG", "STGS", "STW")  # beyond the paper, in every table
TABLES = (
    TableSpec(4, "Efficiency without safety, trajectory 2→11", ("STA", "STB", *STG), ("Td", "Tr", "Dr"),
              (2, 11), {"STA": (7.66, 12.99, 1.24), "STB(EGP)": (7.46, 12.85, 1.24)}),
    TableSpec(5, "Detection with safety, trajectory 2→11", ("STC", "STD", "STV", *STG),
              ("Td", "SPd", "Tr", "Dr"), (2, 11),
              {"STC": (7.87, 2.00, 11.37, 1.38), "STD(EGP)": (8.10, 2.00, 11.26, 1.38)}),
    TableSpec(6, "Safety of the robot's motion, trajectory 2→11", ("STC", "STD", "STV", *STG),
              ("SPd", "SPr", "Dh"), (2, 11), {"STC": (2.00, 1.00, 0.95), "STD(EGP)": (2.00, 1.00, 0.95)}),
    TableSpec(7, "Efficiency, all trials", ("STA", "STB", *STG), ("Td", "Tr", "Dr"), None,
              {"STA": (6.54, 10.92, 0.80), "STB(EGP)": (6.36, 10.62, 0.80)}),
    TableSpec(8, "Safety, all trials", ("STC", "STD", "STV", *STG), ("SPd", "SPr", "Dh"), None,
              {"STC": (1.86, 0.57, 0.82), "STD(EGP)": (2.57, 1.29, 0.96)}),
    TableSpec(9, "Efficiency with eye gaze, all trials", ("STE", "STF", *STG), ("Td", "Tr", "Dr"), None,
              {"STE": (6.66, 10.15, 1.30), "STF(EGP)": (6.80, 9.99, 1.36)}),
    TableSpec(10, "Safety with eye gaze, all trials", ("STE", "STF", *STG), ("SPd", "SPr", "Dh"), None,
              {"STE": (1.71, 1.14, 0.86), "STF(EGP)": (2.14, 1.43, 0.97)}),
)  # fmt: skip

# (what, metric, baseline, with prediction, the paper's figure; None: beyond the paper)
IMPROVEMENTS: tuple[tuple[str, str, str, str, float | None], ...] = (
    ("robot time", "Tr", "STA", "STB", -0.03),
    ("safety (Dh)", "Dh", "STC", "STD", +0.17),
    ("robot time, with gaze", "Tr", "STE", "STF", -0.02),
    ("safety (Dh), with gaze", "Dh", "STE", "STF", +0.13),
    ("detection time", "Td", "STB", "STG", None),
    ("robot time", "Tr", "STB", "STG", None),
    ("safety (Dh)", "Dh", "STB", "STG", None),
    ("detection time, with gaze", "Td", "STF", "STG", None),
    ("robot time, with gaze", "Tr", "STF", "STG", None),
    ("safety (Dh), leaning to safety", "Dh", "STC", "STGS", None),
    ("robot time, leaning to safety", "Tr", "STB", "STGS", None),
    ("robot time, the person's wait", "Tr", "STB", "STW", None),
)
GAZE_SESSIONS = "synthetic-"  # the bundled sessions whose frames carry gaze


def _values(trials: Sequence[Trial], strategy: str, metric: str) -> tuple[list[float], int]:
    chosen = [t for t in trials if t["strategy"] == strategy]
    known = [float(t[metric]) for t in chosen if t[metric] is not None]
    return known, len(chosen) - len(known)


def _select(trials: Sequence[Trial], spec: TableSpec, mode: str) -> list[Trial]:
    return [
        t
        for t in trials
        if t["executor_mode"] == mode
        and (spec.route is None or (t["from_point"], t["to_point"]) == spec.route)
    ]


def table_rows(trials: Sequence[Trial], spec: TableSpec, mode: str) -> list[list[str]]:
    """Header row, then one row per strategy of the table the evaluation ran (in any trial): mean
    (sd) per metric, the best bold; over the paper's trials only."""
    trials = paper_trials(trials)
    chosen = _select(trials, spec, mode)
    ran = {t["strategy"] for t in trials}
    strategies = [s for s in spec.strategies if s in ran]
    means: dict[tuple[str, str], float] = {}
    cells: dict[tuple[str, str], str] = {}
    for s in strategies:
        for m in spec.metrics:
            known, missing = _values(chosen, s, m)
            if not known:
                cells[(s, m)] = "–"
                continue
            mean, sd = float(np.mean(known)), float(np.std(known, ddof=1)) if len(known) > 1 else 0.0
            means[(s, m)] = mean
            cells[(s, m)] = f"{mean:.2f} ({sd:.2f})" + (f" †{missing}" if missing else "")
    for m in spec.metrics:
        ranked = [(means[(s, m)], s) for s in strategies if (s, m) in means]
        if len(ranked) > 1:
            best = min(ranked)[0] if LOWER_IS_BETTER[m] else max(ranked)[0]
            winners = [s for v, s in ranked if math.isclose(v, best, abs_tol=5e-3)]
            if len(winners) < len(ranked):
                for s in winners:
                    cells[(s, m)] = f"**{cells[(s, m)]}**"
    n = {s: sum(t["strategy"] == s for t in chosen) for s in strategies}
    rows = [["ST", "trials", *spec.metrics]]
    rows += [[s, str(n[s]), *(cells[(s, m)] for m in spec.metrics)] for s in strategies]
    return rows


def markdown(rows: list[list[str]]) -> str:
    out = ["| " + " | ".join(rows[0]) + " |", "|" + "---|" * len(rows[0])]
    out += ["| " + " | ".join(r) + " |" for r in rows[1:]]
    return "\n".join(out)


def improvements(trials: Sequence[Trial], mode: str) -> list[dict[str, Any]]:
    """The paper's relative improvements measured here: mean with prediction / mean without − 1,
    over the paper's trials where both have the metric."""
    trials = paper_trials(trials)
    out = []
    for what, metric, base, pred, paper in IMPROVEMENTS:
        pairs: dict[tuple[str, int], dict[str, float]] = {}
        for t in trials:
            if t["executor_mode"] == mode and t["strategy"] in (base, pred) and t[metric] is not None:
                pairs.setdefault((t["session"], t["trial"]), {})[t["strategy"]] = float(t[metric])
        both = [p for p in pairs.values() if len(p) == 2]
        ratio = (
            float(np.mean([p[pred] for p in both]) / np.mean([p[base] for p in both]) - 1) if both else None
        )
        out.append(
            {"what": what, "metric": metric, "baseline": base, "with_prediction": pred,
             "measured": ratio, "paper": paper, "trials": len(both)}
        )  # fmt: skip
    return out


def _mean_of(trials: Sequence[Trial], metric: str, digits: int = 2) -> str:
    known = [float(t[metric]) for t in trials if t.get(metric) is not None]
    return f"{np.mean(known):.{digits}f}" if known else "–"


def beyond_rows(trials: Sequence[Trial], mode: str) -> list[list[str]]:
    """Every strategy that ran, all trials: mean Td, Tr, Dh, SPd; trials with a wrong commit; and
    mean Td over the sessions with gaze; the paper's trials only."""
    trials = paper_trials(trials)
    rows = [["ST", "trials", "Td", "Tr", "Dh", "SPd", "wrong commits", "Td, gaze sessions"]]
    for s in BEYOND:
        chosen = [t for t in trials if t["strategy"] == s and t["executor_mode"] == mode]
        if not chosen:
            continue
        wrong = sum(1 for t in chosen if (t.get("wrong_commits") or 0) > 0)
        gaze = [t for t in chosen if str(t["session"]).startswith(GAZE_SESSIONS)]
        rows.append(
            [s, str(len(chosen)), *(_mean_of(chosen, m) for m in ("Td", "Tr")), _mean_of(chosen, "Dh", 3),
             _mean_of(chosen, "SPd"), f"{wrong} ({wrong / len(chosen):.0%})" if s in STG else "–",
             _mean_of(gaze, "Td")]
        )  # fmt: skip
    return rows


def front_lines(trials: Sequence[Trial], modes: Sequence[str], out: Path) -> list[str]:
    """The (Tr, Dh) figure and, per mode, the paper's strategies both faster and safer than ours."""
    from services.evaluation.front import dominating, front_figure, front_points

    points = front_points(trials)
    figure = front_figure(points, out / "front.png")
    lines = [f"![(Tr, Dh) front]({figure.name})", ""]
    for mode in modes:
        for s in STG:
            if any(p.strategy == s and p.mode == mode for p in points):
                better = dominating(points, s, mode)
                names = ", ".join(f"{p.strategy} (Tr {p.tr:.2f}, Dh {p.dh:.3f})" for p in better)
                lines.append(
                    f"- {s} ({mode}): "
                    + (f"dominated by {names}" if better else "no paper strategy is both faster and safer")
                )
    return [*lines, ""]


def _csv(rows: list[list[str]]) -> str:
    buf = io.StringIO()
    csv.writer(buf).writerows([[c.replace("**", "") for c in r] for r in rows])
    return buf.getvalue()


# -- the person's wait: the robot's arrival (Tr) less the hand's, per speed profile ------------

PROFILE_ORDER = (PAPER_PROFILE, "iso15066")  # then any other, by name
ORACLE_LABEL = f"{ORACLE} (oracle: the final point at the reach's onset)"
WAIT_COLUMNS = ("median wait s", "p90 wait s", "prop first", "no wait", "limit violations")


def paper_trials(trials: Sequence[Trial]) -> list[Trial]:
    """The trials the paper's tables are over: its speed profile, no oracle (a reference, not a
    strategy the paper could have run)."""
    return [t for t in trials if t["strategy"] != ORACLE and profile_of(t) == PAPER_PROFILE]


def profiles(trials: Sequence[Trial]) -> list[str]:
    """The speed profiles the trials kept: the paper's, ISO/TS 15066's, then the rest by name."""
    present = {profile_of(t) for t in trials}
    return [p for p in PROFILE_ORDER if p in present] + sorted(present - set(PROFILE_ORDER))


@dataclass(frozen=True)
class Wait:
    """One strategy's waits in one mode and profile."""

    waits: tuple[float, ...]  # of the trials with one (the robot and the hand both arrived)
    prop_first: int
    without: int  # trials with no wait
    violations: int | None  # None: no trial was checked against a profile

    @property
    def median(self) -> float | None:
        return float(np.median(self.waits)) if self.waits else None

    @property
    def p90(self) -> float | None:
        return float(np.percentile(self.waits, 90)) if self.waits else None


def wait_of(trials: Sequence[Trial], strategy: str, mode: str | None = None) -> Wait:
    """``strategy``'s waits over ``trials`` (all modes if ``mode`` is None)."""
    chosen = [t for t in trials if t["strategy"] == strategy and mode in (None, t["executor_mode"])]
    known = [t for t in chosen if t.get("wait_s") is not None]
    # the recorder's verdict where it gave one; its rule (wait ≤ 0) otherwise
    first = sum(1 for t in known if (t["wait_s"] <= 0 if t.get("prop_first") is None else t["prop_first"]))
    checked = [int(t["limit_violations"]) for t in chosen if t.get("limit_violations") is not None]
    return Wait(
        tuple(float(t["wait_s"]) for t in known),
        first,
        len(chosen) - len(known),
        sum(checked) if checked else None,
    )


def _wait_cells(w: Wait) -> list[str]:
    if not w.waits and not w.without:
        return ["–"] * len(WAIT_COLUMNS)  # the strategy did not run in this mode
    median, p90 = w.median, w.p90
    return [
        "–" if median is None else f"{median:.2f}",
        "–" if p90 is None else f"{p90:.2f}",
        f"{w.prop_first / len(w.waits):.0%} ({w.prop_first}/{len(w.waits)})" if w.waits else "–",
        f"†{w.without}" if w.without else "0",
        "—" if w.violations is None else str(w.violations),
    ]


def wait_rows(trials: Sequence[Trial], profile: str, modes: Sequence[str]) -> list[list[str]]:
    """Header row, one row per strategy that ran in ``profile`` (the lowest median wait of a mode
    bold), then ORC's row apart: it is a reference, never the best."""
    kept = [t for t in trials if profile_of(t) == profile and t["executor_mode"] in modes]
    strategies = strategy_order(kept)
    cells = {s: [c for mode in modes for c in _wait_cells(wait_of(kept, s, mode))] for s in strategies}
    for i, mode in enumerate(modes):
        col = i * len(WAIT_COLUMNS)  # the mode's median
        ranked = [(m, s) for s in strategies if (m := wait_of(kept, s, mode).median) is not None]
        if len(ranked) > 1:
            winners = [s for m, s in ranked if math.isclose(m, min(ranked)[0], abs_tol=5e-3)]
            if len(winners) < len(ranked):
                for s in winners:
                    cells[s][col] = f"**{cells[s][col]}**"
    rows = [["ST", *(f"{mode}: {c}" for mode in modes for c in WAIT_COLUMNS)]]
    rows += [[s, *cells[s]] for s in strategies]
    if any(t["strategy"] == ORACLE for t in kept):
        rows.append([ORACLE_LABEL, *(c for mode in modes for c in _wait_cells(wait_of(kept, ORACLE, mode)))])
    return rows


def wait_verdict(trials: Sequence[Trial], profile: str, modes: Sequence[str]) -> str:
    """One line: the strategy and mode of the lowest median wait against ORC's, and whether that
    strategy's preempt median is at most its complete one."""
    kept = [t for t in trials if profile_of(t) == profile and t["executor_mode"] in modes]
    medians = [
        (m, s, mode)
        for s in strategy_order(kept)
        for mode in modes
        if (m := wait_of(kept, s, mode).median) is not None
    ]
    if not medians:
        return f"- {profile}: no strategy's trial has a wait."
    best_median, best, best_mode = min(medians, key=lambda ms: ms[0])  # a tie: the report's order first
    oracle = wait_of(kept, ORACLE, best_mode).median
    line = f"- {profile}: lowest median wait {best} ({best_mode}), {best_median:.2f} s" + (
        f"; ORC's {oracle:.2f} s ({best_median - oracle:+.2f} s)." if oracle is not None else "; no ORC wait."
    )
    complete, preempt = wait_of(kept, best, "complete").median, wait_of(kept, best, "preempt").median
    if complete is not None and preempt is not None:
        line += (
            f" {best}'s preempt median ≤ its complete median: {'yes' if preempt <= complete else 'no'}"
            f" ({preempt:.2f} s vs {complete:.2f} s)."
        )
    return line


def wait_lines(trials: Sequence[Trial], modes: Sequence[str], out: Path) -> list[str]:
    """The person's wait: a table, a CSV and a figure per speed profile, and each one's verdict."""
    from services.evaluation.figures import wait_figure

    lines = [
        "## The person's wait",
        "",
        "Wait = the robot's arrival (Tr) − the hand's, s: how long the person waits for the prop"
        " (negative: the prop was there first). Prop first: of the trials with a wait; no wait (†n):"
        " the robot or the hand never arrived; limit violations: robot states faster than the profile"
        " allows, summed over the trials (— unchecked). ORC, the oracle, is a reference, not a strategy.",
        "",
    ]
    for profile in profiles(trials):
        rows = wait_rows(trials, profile, modes)
        figure = wait_figure(
            [t for t in trials if t["executor_mode"] in modes], out / f"wait-{profile}.png", profile
        )
        verdict = wait_verdict(trials, profile, modes)
        lines += [f"### Speed profile {profile}", "", markdown(rows), "", verdict, ""]
        lines += [f"![the wait, {profile}]({figure.name})", ""]
        (out / f"wait-{profile}.csv").write_text(_csv(rows))
    return lines


WAIT_FIELDS = ("session", "trial", "from_point", "to_point", "strategy", "executor_mode", "speed_profile",
               "onset_s", "hand_arrival_s", "Tr", "wait_s", "prop_first", "Dh", "limit_steps",
               "limit_violations")  # fmt: skip


def write_waits(trials: Sequence[Trial], path: Path) -> Path:
    """Every trial's wait and limit check, every profile and ORC included (``trials.csv`` keeps the
    paper's): what the README's wait tables are made from."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(WAIT_FIELDS)
    for t in trials:
        writer.writerow(["" if t.get(k) is None else t.get(k) for k in WAIT_FIELDS])
    path.write_text(buffer.getvalue())
    return path


FLAT = ("session", "trial", "from_point", "to_point", "strategy", "executor_mode", "Td", "Tr", "Dr", "SPd",
        "SPr", "Dh", "min_clearance_m", "onset_s", "wrong_commits")  # fmt: skip


def write_report(trials: Sequence[Trial], out: Path, modes: Sequence[str], notes: Sequence[str] = ()) -> Path:
    """The person's wait per speed profile, then the paper's tables (Markdown in ``report.md``, one
    CSV each), improvements and ``trials.csv`` in ``out``; those over the paper's trials only."""
    out.mkdir(parents=True, exist_ok=True)
    lines = ["# hapticflow evaluation", "", *notes, ""]
    if any("wait_s" in t for t in trials):  # records from before the wait have none to show
        lines += wait_lines(trials, modes, out)
        write_waits(trials, out / "waits.csv")
    trials = paper_trials(trials)  # the paper's tables, improvements, front and trials.csv
    strategies_present = {t["strategy"] for t in trials}
    for spec in TABLES:
        if not set(spec.strategies) & strategies_present:
            continue
        for mode in modes:
            rows = table_rows(trials, spec, mode)
            if all(r[1] == "0" for r in rows[1:]):
                continue
            lines += [f"## Table {spec.number} ({mode}): {spec.title}", "", markdown(rows), ""]
            (out / f"table{spec.number}-{mode}.csv").write_text(_csv(rows))
        paper = [["paper", "", *spec.metrics]] + [
            [k, "", *(f"{v:.2f}" for v in vs)] for k, vs in spec.paper.items()
        ]
        lines += [f"Paper's Table {spec.number}:", "", markdown(paper), ""]
    lines += ["## Relative improvements (with prediction vs without)", ""]
    rows = [["change", "mode", "measured", "paper", "trials"]]
    for mode in modes:
        for imp in improvements(trials, mode):
            measured = "–" if imp["measured"] is None else f"{imp['measured']:+.1%}"
            label = f"{imp['what']}: {imp['with_prediction']} vs {imp['baseline']}"
            theirs = "beyond the paper" if imp["paper"] is None else f"{imp['paper']:+.0%}"
            if imp["trials"]:
                rows.append([label, mode, measured, theirs, str(imp["trials"])])
    lines += [markdown(rows), ""]
    (out / "improvements.csv").write_text(_csv(rows))
    if set(STG) & strategies_present:
        lines += ["## Beyond the paper: every strategy, all trials", ""]
        for mode in modes:
            rows = beyond_rows(trials, mode)
            lines += [f"### {mode}", "", markdown(rows), ""]
            (out / f"beyond-{mode}.csv").write_text(_csv(rows))
        lines += ["## Speed against safety", "", *front_lines(trials, modes, out)]
    with open(out / "trials.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(FLAT)
        writer.writerows([[t.get(k) for k in FLAT] for t in trials])
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path


# -- an evaluation's files read back (``report eval``, ``report compare-trials``) -------------

# the fields of a trial record the report and a comparison read, and the JSON they take
TRIAL_FIELDS: dict[str, str] = {
    "session": "a string", "trial": "an integer", "strategy": "a string", "executor_mode": "a string",
    "from_point": "an integer or null", "to_point": "an integer or null",
    **{metric: "a number or null" for metric in LOWER_IS_BETTER},
}  # fmt: skip
OPTIONAL_FIELDS: dict[str, str] = {
    "wrong_commits": "an integer or null", "wait_s": "a number or null", "prop_first": "a boolean or null",
    "speed_profile": "a string or null", "limit_violations": "an integer or null",
}  # fmt: skip


def _is(value: object, kind: str) -> bool:
    """``value`` (as ``json`` reads it) is of ``kind``, one of ``TRIAL_FIELDS``'s."""
    if value is None:
        return kind.endswith(" or null")
    if isinstance(value, bool) or kind.startswith("a boolean"):
        return isinstance(value, bool) and kind.startswith("a boolean")
    if kind.startswith("a string"):
        return isinstance(value, str)
    return isinstance(value, int) if kind.startswith("an integer") else isinstance(value, int | float)


def _kind(value: object) -> str:
    names = {dict: "an object", list: "an array", str: "a string", bool: "a boolean", type(None): "null"}
    return names.get(type(value), "a number")


def read_json(path: Path) -> Any:
    """A JSON file's value; one that does not open or is not JSON is a ``BadFile`` naming where."""
    with text_file(path) as f:
        try:
            return json.load(f)
        except UnicodeDecodeError:
            raise  # text_file names where the file stops being UTF-8
        except json.JSONDecodeError as err:
            raise BadFile(path, f"line {err.lineno}, column {err.colno}", f"not JSON: {err.msg}") from None
        except (ValueError, RecursionError) as err:  # an integer of over 4300 digits; nested too deep
            raise BadFile(path, None, f"not JSON this reader takes: {type(err).__name__}: {err}") from None


def read_trials(path: Path) -> list[Trial]:
    """An evaluation's trial records (``eval --json``, an evaluation's ``trials.json``): a file whose
    records lack a field the report reads, or hold one of another type, is a ``BadFile`` naming it."""
    data = read_json(path)
    records = data.get("trials") if isinstance(data, dict) else None
    if not isinstance(records, list):
        raise BadFile(path, None, f'not an evaluation\'s trials: {_kind(data)} with no "trials" array')
    for index, record in enumerate(records):
        where = f"trials[{index}]"
        if not isinstance(record, dict):
            raise BadFile(path, where, f"{_kind(record)}, not a trial record (an object)")
        missing = [name for name in TRIAL_FIELDS if name not in record]
        if missing:
            raise BadFile(path, where, f"no field {', '.join(missing)}: not a trial record")
        for name, kind in (TRIAL_FIELDS | OPTIONAL_FIELDS).items():
            if name in record and not _is(record[name], kind):
                value = record[name]
                raise BadFile(path, where, f"field {name} = {preview(value)}: {_kind(value)}, not {kind}")
    return records


def read_run(path: Path) -> dict[str, Any]:
    """An evaluation's ``run.json``: its ``modes`` and ``notes`` (the report's head) or, without
    notes, what they are made of; else a ``BadFile`` naming the field."""
    from services.executor.settings import MODES

    run = read_json(path)
    if not isinstance(run, dict):
        raise BadFile(path, None, f"{_kind(run)}, not an evaluation's run (an object)")
    noted = bool(run.get("notes"))
    for name in ("modes", "notes") if noted else ("modes", "sessions", "strategies"):
        value = run.get(name)
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise BadFile(path, f"field {name}", f"{preview(value)}: not an array of strings")
    unknown = [m for m in run["modes"] if m not in MODES]  # a mode names the report's files
    if unknown:
        raise BadFile(path, "field modes", f"{preview(unknown)}: not executor modes ({', '.join(MODES)})")
    if noted:
        return run
    for name in ("runs", "agree"):
        if not _is(run.get(name), "an integer"):
            raise BadFile(path, f"field {name}", f"{preview(run.get(name))}: not an integer")
    timings = run.get("timings_s")
    if not isinstance(timings, dict) or not all(_is(v, "a number") for v in timings.values()):
        raise BadFile(path, "field timings_s", f"{preview(timings)}: not an object of numbers")
    return run
