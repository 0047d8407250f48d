"""``hapticflow report readme``: the README's figures, regenerated from the files that hold them.

A generated block of the README sits between two markers::

    <!-- generated: NAME (from FILES; `hapticflow report readme` rewrites it) -->
    ...
    <!-- end generated: NAME -->

Each NAME has one renderer here, which reads its JSON (``results/bench/*.json``, written by the
commands of ``make bench``) or CSV (``results/eval/``, written by ``make eval``) and returns the
Markdown. Each block ends with the command, the machine and the commit its figures came from, so
a reader can re-run it. ``--check`` rewrites nothing and fails where the README differs, so a
figure cannot drift from its file.
"""

from __future__ import annotations

import csv
import json
import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from services.evaluation.report import (
    TABLES,
    improvements,
    markdown,
    profiles,
    table_rows,
    wait_rows,
    wait_verdict,
)
from services.stack import REPO

BENCH = Path("results/bench")
EVAL = Path("results/eval")
BLOCK = re.compile(
    r"(?P<open><!-- generated: (?P<name>[\w-]+) [^\n]*-->\n)(?P<body>.*?)"
    r"(?P<close><!-- end generated: (?P=name) -->)",
    re.DOTALL,
)


_TEXT = {"session", "strategy", "executor_mode"}  # the columns of trials.csv that are not numbers


@dataclass(frozen=True)
class Source:
    """The files one block is made from, read relative to the repository."""

    root: Path

    def json(self, name: str) -> dict[str, Any]:
        data: dict[str, Any] = json.loads((self.root / BENCH / name).read_text())
        return data

    def trials(self, name: str = "trials.csv") -> list[dict[str, Any]]:
        """``results/eval/trials.csv`` (or ``name`` there) with its numbers as numbers and empty
        cells as None."""
        ints = {"trial", "from_point", "to_point"}
        text = (self.root / EVAL / name).read_text()
        rows = []
        for row in csv.DictReader(text.splitlines()):
            rows.append(
                {
                    k: (None if v == "" else int(v) if k in ints else v if k in _TEXT else float(v))
                    for k, v in row.items()
                }
            )
        return rows

    def waits(self, name: str = "waits.csv") -> list[dict[str, Any]]:
        """``results/eval/waits.csv`` (or ``name`` there): every trial's wait, every profile and ORC."""
        text = (self.root / EVAL / name).read_text()
        words = {"session", "strategy", "executor_mode", "speed_profile"}
        ints = {"trial", "from_point", "to_point", "limit_steps", "limit_violations"}
        rows = []
        for row in csv.DictReader(text.splitlines()):
            record: dict[str, Any] = {}
            for k, v in row.items():
                if v == "":
                    record[k] = None
                elif k in words:
                    record[k] = v
                elif k == "prop_first":
                    record[k] = v == "True"
                else:
                    record[k] = int(v) if k in ints else float(v)
            rows.append(record)
        return rows

    def eval_run(self) -> dict[str, Any]:
        data: dict[str, Any] = json.loads((self.root / EVAL / "run.json").read_text())
        return data


def made_by(*results: dict[str, Any]) -> str:
    """The closing line of a block: each command, and the machine and commit it ran on."""
    provs = [r["provenance"] for r in results]
    commands = ", ".join(f"`{p['command']}`" for p in provs)
    first = provs[0]
    m = first["machine"]
    commits = sorted({p["commit"] for p in provs})
    days = sorted({p["date"][:10] for p in provs})
    return (
        f"<sub>From {commands}: {m['cpu']}, {m['cores']} cores, {m['memory_gib']} GiB, Python "
        f"{m['python']}, commit {', '.join(commits)}, {', '.join(days)}.</sub>"
    )


def _ms(value: float) -> str:
    """Milliseconds to three significant figures (0.37, 8.75, 21.4, 101)."""
    if value >= 100:
        return f"{value:.0f}"
    if value >= 10:
        return f"{value:.1f}"
    return f"{value:.2f}"


def _bold_min(cells: list[str], values: list[float]) -> list[str]:
    best = min(values)
    return [
        f"**{c}**" if math.isclose(v, best, rel_tol=1e-12) else c for c, v in zip(cells, values, strict=True)
    ]


# --- Prediction --------------------------------------------------------------------------------


def table1(src: Source) -> str:
    """The paper's Table 1: time per update per model and window, and the log-likelihoods."""
    r = src.json("gp.json")
    models, paper = r["models"], r["paper_ms"]
    timed = [m for m in ("basic", "holrd", "egp", "cgp", "sklearn") if m in models]
    head = [f"{'**egp**' if m == 'egp' else m} ms (p99)" for m in timed]
    rows = [
        [
            "window (s)",
            *head,
            "egp LL (gap)",
            "cgp LL (gap)",
            "basic/holrd/sklearn LL",
            "paper ms basic / holrd / EGP",
        ]
    ]
    for i, w in enumerate(r["window_s"]):
        cells = []
        for m in timed:
            cell = f"{_ms(models[m]['median_ms'][i])} ({_ms(models[m]['p99_ms'][i])})"
            cells.append(f"**{cell.split(' ')[0]}** {cell.split(' ', 1)[1]}" if m == "egp" else cell)
        exact = sorted(
            {f"{models[m]['loglik'][i]:.1f}" for m in ("basic", "holrd", "sklearn") if m in models}
        )
        rows.append(
            [
                str(w),
                *cells,
                f"{models['egp']['loglik'][i]:.1f} ({models['egp']['loglik_gap'][i]:.3f})",
                f"{models['cgp']['loglik'][i]:.1f} ({models['cgp']['loglik_gap'][i]:.3f})",
                " / ".join(exact),
                f"{paper['basic'][i]} / {paper['holrd'][i]} / {paper['egp'][i]}",
            ]
        )
    i = r["window_s"].index(2.0)
    egp = models["egp"]
    holrd_slower = all(
        h > b for h, b in zip(models["holrd"]["median_ms"], models["basic"]["median_ms"], strict=True)
    )
    text = [
        markdown(rows),
        "",
        f"At 2.0 s one EGP update (six GPs refit, mean and variance) is {_ms(egp['median_ms'][i])} ms median "
        f"(p99 {_ms(egp['p99_ms'][i])} ms): {egp['speedup_vs_sklearn'][i]:.0f}× faster than scikit-learn in "
        f"the same run and {paper['egp'][i] / egp['median_ms'][i]:.1f}× faster than the paper's C++ "
        f"({paper['egp'][i]} ms), {egp['loglik_gap'][i]:.3f} nats from the converged optimum."
        + (
            " george's HODLR is *slower* than dense Cholesky at every window here (n ≤ 102: its per-call "
            "overhead dominates), unlike the paper's C++."
            if holrd_slower
            else ""
        ),
        "",
        made_by(r),
    ]
    return "\n".join(text)


PREDICT_SETS = (
    ("predict-bundled.json", "bundled real kinesis + synthetic p01"),
    ("predict-kinesis-bad.json", "kinesis `rtgData_bad` (60 real reaches at 85 Hz, not bundled)"),
    ("predict-assembly.json", "human_assembly (3 recordings, not bundled)"),
)
PREDICT_MODELS = ("cgp", "egp", "egp-converged", "cv", "none")


def table2(src: Source) -> str:
    """The paper's Table 2: RMSE and MAPE at the horizon per data set and model, and what was scored."""
    rows = [
        ["data", *(m if m != "none" else "none (hold)" for m in PREDICT_MODELS), "paper EGP / Holrd (15 %)"]
    ]
    counts = [
        [
            "data",
            "frames",
            "scored (cgp)",
            "left out: prediction not valid",
            "left out: target past the trial's end",
        ]
    ]
    made = []
    for number, (name, label) in enumerate(PREDICT_SETS):
        r = src.json(name)
        made.append(r)
        by_model = {x["model"]: x for x in r["results"] if math.isclose(x["horizon_frac"], 0.15)}
        present = [by_model[m] for m in PREDICT_MODELS]
        rmse = [f"{x['rmse_m']:.4f} ({x['rmse_moving_m']:.3f})" for x in present]
        mape = [f"{x['mape_pct']:.2f}" if x["mape_pct"] < 10 else f"{x['mape_pct']:.1f}" for x in present]
        paper = ("0.009 / 0.010", "3.80 / 4.92") if number == 0 else ("", "")
        rows.append([f"{label}, RMSE (moving)", *_bold_min(rmse, [x["rmse_m"] for x in present]), paper[0]])
        rows.append(["same, MAPE %", *_bold_min(mape, [x["mape_pct"] for x in present]), paper[1]])
        not_valid = sorted({x["not_valid"] for x in present})
        cgp = by_model["cgp"]
        counts.append(
            [
                label.split(" (")[0],
                str(cgp["frames"]),
                str(cgp["n"]),
                f"{cgp['not_valid']} (cgp); {min(not_valid)}–{max(not_valid)} over the models"
                if len(not_valid) > 1
                else str(cgp["not_valid"]),
                str(cgp["past_end"]),
            ]
        )
    text = [
        markdown(rows),
        "",
        "Only valid predictions are scored (a prediction is not valid while the model's window fills "
        "after a trial starts, and for 10 samples after a tracker gap, jump or freeze), and only those "
        "whose target time lies within the trial:",
        "",
        markdown(counts),
        "",
        made_by(*made),
    ]
    return "\n".join(text)


def cells(src: Source) -> str:
    """How many cells one predictor process serves at 34 Hz."""
    r, regular, belief = src.json("cells.json"), src.json("cells-regular.json"), src.json("cells-belief.json")
    steps = {int(s["cells"]): s for s in r["steps"]}
    best = r["max_cells"]
    passed = sorted(n for n, s in steps.items() if s["passed"])
    below = [n for n in passed if n < best]
    failed = sorted(n for n, s in steps.items() if not s["passed"])
    parts = [f"**{best} cells** (p50 {_ms(steps[best]['p50_ms'])} ms, p99 {_ms(steps[best]['p99_ms'])} ms"]
    if below:
        parts.append(f"; {below[-1]} cells p99 {_ms(steps[below[-1]]['p99_ms'])} ms")
    if failed:
        f = steps[failed[0]]
        why = (
            "p99" if f["answered"] == f["frames"] else f"{f['frames'] - f['answered']} frames unanswered, p99"
        )
        parts.append(f"; {failed[0]} cells fail with {why} {_ms(f['p99_ms'])} ms")
    reg_steps = {int(s["cells"]): s for s in regular["steps"]}
    reg = reg_steps.get(regular["max_cells"])
    parts.append(
        f"); with regular stamps {regular['max_cells']}"
        + (f" (p99 {_ms(reg['p99_ms'])} ms)" if reg else "")
        + "."
    )
    with_belief = {int(s["cells"]): s for s in belief["steps"]}
    same = [n for n in sorted(steps) if n in with_belief and steps[n].get("predictor_cpu_pct")]
    if same:
        n = same[-1]
        parts.append(
            f" With the goal belief published too (`--goal-belief`): {belief['max_cells']} cells; at {n}"
            f" cells p99 {_ms(with_belief[n]['p99_ms'])} ms against {_ms(steps[n]['p99_ms'])} ms, CPU"
            f" {with_belief[n]['predictor_cpu_pct']:.0f} % against {steps[n]['predictor_cpu_pct']:.0f} %."
        )
    half = max((n for n in steps if n <= best // 2), default=None)
    cpu = [f"{s['predictor_cpu_pct']:.0f} % of one core at {n} cells"
           for n, s in sorted(steps.items(), reverse=True)
           if s.get("predictor_cpu_pct") is not None and n in (best, half)]  # fmt: skip
    text = [
        "Here: "
        + "".join(parts)
        + (f" The predictor process's CPU (from `/proc`): {', '.join(cpu)}." if cpu else ""),
        f"Each step runs {r['seconds_per_step']:g} s; its p50 and p99 leave out the first 15 % of the step's "
        "answers (new cells warm up), and a step passes only if every frame is answered.",
        "",
        made_by(r, regular, belief),
    ]
    return "\n".join(text)


# --- Robot -------------------------------------------------------------------------------------

PAPER_SEGMENTS = {(2, 12): "≈ 3.2 s (6.31 → 9.51 s)", (12, 11): "3.49 s (9.51 → 13.00 s)",
                  (2, 24): "2.79 s (6.12 → 8.91 s)", (24, 11): "2.46 s (8.91 → 11.37 s)"}  # fmt: skip


def library(src: Source) -> str:
    """The trajectory library's counts and the segments of the paper's §VI-A example."""
    r = src.json("library.json")
    rows = [["segment", "ours", "paper"]]
    for p in r["pairs"]:
        pair = (p["from"], p["to"])
        rows.append(
            [
                f"{pair[0]}→{pair[1]}",
                f"{p['duration_s']:.2f} s (≤ {p['speed_limit_m_s']} m/s)",
                PAPER_SEGMENTS.get(pair, ""),
            ]
        )
    text = [
        f"Here: {r['segments']} segments, {len(r['unsafe'])} unsafe, median {r['duration_median_s']:.2f} s, "
        f"smallest clearance {r['min_clearance_m']:.3f} m. Segments of the paper's §VI-A example:",
        "",
        markdown(rows),
        "",
        made_by(r),
    ]
    return "\n".join(text)


# --- Selection ---------------------------------------------------------------------------------

PAPER_TIMELINE = {
    "paper STA (§VI-A.2)": "2, 12 at 6.3, 6 at 6.4, 8 at 6.84, 9 at 7.22, 10 at 7.43, 11 at 7.63",
    "paper STB": '2, 12 at 6.17, 6 at 6.22, 8 at 6.67, 9 at 7.09, 10 at 7.22, 11 at "12.8"',
}


def timeline(src: Source) -> str:
    """When STA and STB change their point along the real 2→11 reach, against the paper's."""
    r = src.json("timeline-2-11.json")
    rows = [["", "detections (s since the trial's first frame)"]]
    for name, changes in r["strategies"].items():
        rows.append(
            [
                name,
                ", ".join(
                    str(c["point"]) if c["t_s"] == 0 else f"{c['point']} at {c['t_s']:.2f}" for c in changes
                ),
            ]
        )
    rows += [[k, v] for k, v in PAPER_TIMELINE.items()]
    return "\n".join([markdown(rows), "", made_by(r)])


def intent(src: Source) -> str:
    """intent-eval on the bundled sessions (and their real kinesis trials alone): accuracy at each
    fraction of the reach per method, settling, stg's wrong commits, the belief's calibration; and
    the belief's cost per frame as the predictor pays it (``bench belief``)."""
    named = [
        ("all {} bundled trials", "intent-bundled.json"),
        ("kinesis-cc25 ({} real)", "intent-kinesis.json"),
        ("kitchen, {} real eye–hand reaches", "intent-kitchen.json"),
        ("the same without their gaze", "intent-kitchen-hand.json"),
        ("kinesis, {} real reaches to grasp", "intent-kinesis-targets.json"),
        ("assembly, {} real wrist reaches", "intent-assembly-targets.json"),
    ]
    runs = [(label.format(r["trials"]), r) for label, r in ((lb, src.json(f)) for lb, f in named)]
    rows = [["data", "method", "10 %", "25 %", "50 %", "75 %", "settles (median s after onset)"]]
    for label, r in runs:
        settle = {x["method"]: x for x in r["settle"]}
        for k, method in enumerate(dict.fromkeys(x["method"] for x in r["results"])):
            accuracy = [f"{x['accuracy']:.2f}" for x in r["results"] if x["method"] == method]
            name = f"**{method}** (default)" if method == r["default_method"] else method
            median = settle[method]["median_s"]
            rows.append(
                [label if k == 0 else "", name, *accuracy, "never" if median is None else f"{median:.2f}"]
            )
    lines = [markdown(rows), ""]
    for label, r in runs:
        c = r["calibration"]
        lines.append(
            f"- {label}: stg wrong commits {r['wrong_commit_rate']['stg']:.1%}; the belief's log loss"
            f" {c['log_loss']:.2f}, Brier {c['brier']:.2f}."
        )
    lines.append(
        "- Reaches to known targets without them (kinesis, assembly): `hapticflow sessions reach-targets`"
        " cuts the reaches and clusters where they end into points (kinesis: one object, and the hand's"
        " home; assembly: the places the wrist rests twice or more)."
    )
    cost = src.json("belief.json")
    per = ", ".join(f"{s['median_us']:.0f} µs at {s['cells']}" for s in cost["steps"])
    lines.append(f"- Cost per frame, a batch of N cells' frames at once (median): {per}.")
    return "\n".join([*lines, "", made_by(*(r for _, r in runs), cost)])


ALPHA_METRICS = (("Td", 2), ("Tr", 2), ("SPd", 2), ("SPr", 2), ("Dh", 3))


def alpha_readings(src: Source) -> str:
    """The four readings of α and r₂ (``AlphaOn`` × ``R2From``) for STC/STD/STF/STV, complete mode,
    the default's rows bold, and what the default changes against Alg. 4/5's as-written α."""
    from services.selector.core import AlphaOn, Params, R2From

    r = src.json("alpha-readings.json")
    means = [m for m in r["means"] if m["mode"] == "complete"]
    default = {"alpha_on": str(Params.alpha_on), "r2_from": str(Params.r2_from)}
    as_written = {"alpha_on": str(AlphaOn.DISTANCE), "r2_from": str(R2From.PREDICTED)}

    def cells(m: dict[str, Any]) -> list[str]:
        out = ["–" if m[k] is None else f"{m[k]:.{n}f}" for k, n in ALPHA_METRICS]
        return [*out, "–" if m["min_clearance_m"] is None else f"{m['min_clearance_m']:.3f}"]

    rows = [["ST", "α on", "r₂ from", *(k for k, _ in ALPHA_METRICS), "min clearance"]]
    for strategy in r["strategies"]:
        of = [m for m in means if m["strategy"] == strategy]
        if len({tuple(cells(m)) for m in of}) == 1:  # unaffected by either reading (STC)
            rows.append([strategy, "any", "any", *cells(of[0])])
            continue
        for m in of:
            row = [strategy, m["setting"]["alpha_on"], m["setting"]["r2_from"], *cells(m)]
            rows.append([f"**{c}**" for c in row] if m["setting"] == default else row)

    def at(strategy: str, setting: dict[str, str]) -> dict[str, Any]:
        return next(m for m in means if m["strategy"] == strategy and m["setting"] == setting)

    changes = []
    for strategy in ("STD", "STF", "STV"):
        new, old = at(strategy, default), at(strategy, as_written)
        changes.append(
            f"{strategy} SPd {new['SPd']:.2f} (was {old['SPd']:.2f}), Dh {new['Dh']:.3f} "
            f"({old['Dh']:.3f}), Tr {new['Tr'] - old['Tr']:+.2f} s"
        )
    stc = at("STC", default)
    trials = sorted({m["trials"] for m in means})
    text = [
        markdown(rows),
        "",
        f"Mean over {'/'.join(map(str, trials))} trials ({len(r['sessions'])} sessions), complete mode, "
        f"in-process. Bold: the default, α on the {default['alpha_on']} and r₂ from the "
        f"{default['r2_from']}; against α on the distance with r₂ from the predicted hand (the former "
        f"default): {'; '.join(changes)} (STC: SPd {stc['SPd']:.2f}, Dh {stc['Dh']:.3f}, Tr "
        f"{stc['Tr']:.2f} s).",
        "",
        made_by(r),
    ]
    return "\n".join(text)


# --- Evaluation --------------------------------------------------------------------------------


def _process_use(run: dict[str, Any]) -> str:
    """Each process's CPU seconds and peak RSS in the processes' run (run.json 'processes')."""
    use = run.get("processes") or {}
    if not use:
        return ""
    parts = ", ".join(f"{n} {u['cpu_s'] or 0:.0f} s / {u['peak_rss_mb'] or 0:.0f} MB" for n, u in use.items())
    return f" CPU and peak RSS per process (from `/proc`): {parts}."


def eval_headline(src: Source) -> str:
    """Tables 7–10 (all trials, complete mode) with the paper's, and the relative improvements."""
    trials, run = src.trials(), src.eval_run()
    parts = []
    for spec in TABLES:
        if spec.route is not None:
            continue
        rows = table_rows(trials, spec, "complete")
        rows[0] = [f"Table {spec.number}: {spec.title.split(',')[0].lower()}", *rows[0][1:]]
        rows += [[f"paper {k}", "", *(f"{v:.2f}" for v in vs)] for k, vs in spec.paper.items()]
        parts += [markdown(rows), ""]
    imp = [["change (mean over the trials both have)", "complete", "preempt", "paper"]]
    by_mode = {mode: improvements(trials, mode) for mode in ("complete", "preempt")}
    for i, c in enumerate(by_mode["complete"]):
        p = by_mode["preempt"][i]
        imp.append(
            [
                f"{c['what']}: {c['with_prediction']} vs {c['baseline']}",
                "–" if c["measured"] is None else f"{c['measured']:+.1%}",
                "–" if p["measured"] is None else f"{p['measured']:+.1%}",
                "beyond the paper" if c["paper"] is None else f"{c['paper']:+.0%}",
            ]
        )
    t = run["timings_s"]
    profiles_run = run.get("speed_profiles") or ["paper"]
    in_process = {
        name: t[f"in_process_{name}_s" if i else "in_process_s"]
        for i, name in enumerate(profiles_run)
        if (f"in_process_{name}_s" if i else "in_process_s") in t
    }
    agree = (
        f"the processes and in-process agree on {run['agree']} of {run.get('processes_runs') or run['runs']}"
        f" trials run both ways"
        if run["processes_run"]
        else "in-process only"
    )
    parts += [
        markdown(imp),
        "",
        f"{run['runs']} trials ({len(run['sessions'])} sessions × {len(run['strategies'])} strategies × "
        f"{len(run['modes'])} modes × {len(profiles_run)} speed profiles, {', '.join(profiles_run)}); {agree}"
        f"{f' (under {profiles_run[0]})' if run['processes_run'] else ''}. Times: "
        f"{t.get('processes_s', 0):.0f} s through the processes, "
        + ", ".join(f"{v:.0f} s in-process ({k})" for k, v in in_process.items())
        + f", {t['total_s']:.0f} s in all with the report and the figures."
        + _process_use(run),
        "",
        made_by(run),
    ]
    return "\n".join(parts)


def waits(src: Source) -> str:
    """The person's wait per speed profile, strategy and mode, ORC apart, and each profile's verdict."""
    trials, run = src.waits(), src.eval_run()
    modes = run["modes"]
    parts = []
    for profile in profiles(trials):
        parts += [f"**{profile}**", "", markdown(wait_rows(trials, profile, modes)), ""]
        parts += [wait_verdict(trials, profile, modes), ""]
    parts.append(made_by(run))
    return "\n".join(parts)


def speed_profile(src: Source) -> str:
    """The iso15066 profile's numbers as derived (``services/safety``), and the online check's cost."""
    from services.safety import iso15066
    from services.safety.profiles import load_profile

    p = load_profile("iso15066")  # the bundled one (its file is this block's first source)
    hand, chest = iso15066.REGIONS["hand_finger"], iso15066.REGIONS["chest"]
    rows = [
        ["quantity", "value", "from"],
        ["prop: hand's transient contact, everywhere", f"{p.contact_m_s:.3f} m/s",
         f"F = 2 × {hand.quasi_static_force_n:.0f} N, k = {hand.spring_constant_n_mm:.0f} N/mm,"
         f" m_H = {hand.effective_mass_kg} kg (Tables A.2, A.3); v = F/√(μk)"],
        ["prop at the torso (the human sphere)", f"{p.torso_contact_m_s:.3f} m/s at contact",
         f"chest: F = 2 × {chest.quasi_static_force_n:.0f} N, k = {chest.spring_constant_n_mm:.0f} N/mm,"
         f" m_H = {chest.effective_mass_kg:.0f} kg; farther, the speed it can brake to that from"],
        ["head (no contact, 5.5.5.1)", "speed and separation monitoring",
         "S_p = v_h(T_r + T_s) + v_r T_r + S_s + C + Z"],
        ["v_h, the person's approach", f"{p.human_speed_m_s} m/s", "ISO/TS 15066 5.5.4.2 (ISO 13855)"],
        ["T_r, the pipeline's reaction", f"{p.reaction_s * 1000:.0f} ms",
         "1/34 s + end-to-end p99 (latency-scene.json) + 8 ms"],
        ["the stop (T_s, S_s)", f"{p.stop_decel_rad_s2} rad/s², fastest joint",
         "UR5 manual, Appendix A: 183°/s to rest in 530 ms; the prop at that × its lever"],
        ["C + Z_d + Z_r", f"{p.margin_m * 100:.2f} cm", "tracked person: C = 0; 2 cm tracking, 0.1 mm robot"],
        ["joints", f"{p.joint_speed_rad_s:.4f} rad/s, {p.joint_accel_rad_s2} rad/s²",
         "UR5 180°/s; Universal_Robots_ROS2_Driver ur_moveit_config joint_limits.yaml"],
    ]  # fmt: skip
    guard = src.json("speed-guard.json")
    lib = src.json("library-iso15066.json")
    return "\n".join(
        [
            markdown(rows),
            "",
            f"Its library: {lib['segments']} segments, {len(lib['unsafe'])} unsafe, median"
            f" {lib['duration_median_s']:.2f} s (the paper's: 2.35 s). The online check costs"
            f" {guard['guard_median_us']:.0f} µs a control period (p99 {guard['guard_p99_us']:.0f} µs;"
            f" one forward kinematics call: {guard['fk_median_us']:.1f} µs), {guard['steps']} periods with a"
            " tracked head leaning toward the path.",
            "",
            made_by(guard, lib),
        ]
    )


# --- Benchmark ---------------------------------------------------------------------------------


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}" + ("" if n == 1 else "es" if noun.endswith("s") else "s")


def _hop(r: dict[str, Any], name: str) -> str:
    h = r["hops"][name]
    return f"p50 {_ms(h['p50_ms'])} ms / p99 {_ms(h['p99_ms'])} ms"


def replay(src: Source) -> str:
    acked, four, realtime = (src.json(f"replay-{n}.json") for n in ("acked", "acked-inflight4", "realtime"))
    text = [
        f"Here: **acked** (the bridge sends frame k+1 once the robot state of frame k is back) "
        f"{acked['frames_per_s']:.0f} frames/s, end to end {_hop(acked, 'end_to_end')}; with "
        f"`--inflight 4` {four['frames_per_s']:.0f} frames/s; **realtime** {realtime['frames_per_s']:.1f} "
        f"frames/s with end to end {_hop(realtime, 'end_to_end')} (tracker→predictor "
        f"{_hop(realtime, 'tracker->predictor')}).",
        "",
        made_by(acked, four, realtime),
    ]
    return "\n".join(text)


def latency(src: Source) -> str:
    r = src.json("latency-10min.json")
    e2e = r["hops"]["end_to_end"]
    hops = ", ".join(
        f"{name.replace('->', '→')} {_ms(r['hops'][name]['p50_ms'])} / {_ms(r['hops'][name]['p99_ms'])}"
        for name in ("tracker->predictor", "predictor->selector", "selector->executor")
    )
    text = [
        f"{r['seconds'] / 60:g} minutes here: {r['frames']} frames, "
        f"**{_count(r['deadline_misses'], 'deadline miss')}**, end to end **p50 {_ms(e2e['p50_ms'])} ms, "
        f"p99 {_ms(e2e['p99_ms'])} ms** (max "
        f"{_ms(e2e['max_ms'])} ms); {hops} ms (p50 / p99).",
        "",
        made_by(r),
    ]
    return "\n".join(text)


def soak(src: Source) -> str:
    r = src.json("soak-10min.json")
    mem = ", ".join(
        f"{name} {m['first_mb']:.1f} → {m['last_mb']:.1f} MB ({m['mb_per_min']:+.2f} MB/min)"
        for name, m in r["memory"].items()
        if m["first_mb"] is not None and m["mb_per_min"] is not None
    )
    windows = [s["e2e_p99_ms"] for s in r["samples"] if s["e2e_p99_ms"] is not None]
    text = [
        f"Over {r['minutes']:g} minutes here: {r['states']} robot states (the count is of `executor/state` "
        f"messages the bench received, one per frame answered end to end), "
        f"{_count(r['deadline_misses'], 'deadline miss')}; end to end p99 {_ms(r['e2e_p99_first_ms'])} ms "
        f"in the first {r['sample_s']:g} s window and "
        f"{_ms(r['e2e_p99_last_ms'])} ms in the last (range over the windows {_ms(min(windows))}–"
        f"{_ms(max(windows))} ms). Memory, first sample → last (least squares over the samples after the "
        f"first): {mem}.",
        "",
        made_by(r),
    ]
    return "\n".join(text)


def sweep_cost(src: Source) -> str:
    local, ray = src.json("sweep-local.json"), src.json("sweep-ray.json")
    tl, tr = local["timing"], ray["timing"]
    cores = local["provenance"]["machine"]["cores"]
    tasks = tl["runs"]
    per_task = tl["task_median_s"]
    slowest = tl.get("task_max_s", per_task)
    overhead = (tr["wall_s"] - tl["wall_s"]) / tasks
    settings = len({m["label"] for m in local["means"]})
    text = [
        f"Here ({cores} cores), a sweep of {settings} settings × {len(local['sessions'])} sessions × "
        f"{len(local['strategies'])} strategies ({', '.join(local['strategies'])}) × "
        f"{len(local['modes'])} mode: {tasks} tasks, {sum(m['trials'] for m in local['means'])} trials. "
        f"**local {tl['wall_s']:.0f} s, ray {tr['wall_s']:.0f} s** on this one machine (a Ray instance "
        f"of its {cores} cores started by the command, included), {overhead:+.2f} s a task for Ray; a task "
        f"takes {per_task:.1f} s (median) of one core, {tl['task_sum_s']:.0f} s of CPU in all; a worker's "
        f"first also builds its chain of cores (the slowest task: {slowest:.1f} s). So a "
        f"cluster of C cores takes about {tasks} × {per_task:.1f} s / C for this sweep, plus that start-up "
        f"once per worker: {tasks * per_task / 32 + slowest:.0f} s on 32.",
        "",
        made_by(local, ray),
    ]
    return "\n".join(text)


def tune_against_grid(src: Source) -> str:
    r = src.json("tune.json")
    name, unit = r["objective"], "s" if r["objective"] in ("Td", "Tr") else "m"
    scores = [row["score"] for row in r["settings"] if row["score"] is not None] or [float("nan")]

    def winner(source: str) -> str:
        b = r["best"][source]
        if b is None:
            return f"{source}: none feasible"
        setting = " ".join(f"{k}={v}" for k, v in b["setting"].items())
        return f"{source} **{b['value']:.3f} {unit}** (its setting no. {b['index']}, `{setting}`)"

    marks = sorted({max(1, r["budget"] // 3), max(1, 2 * r["budget"] // 3), r["budget"]})
    curves = "; ".join(
        f"{source} "
        + " / ".join(f"{c[m - 1]:.3f}" if m <= len(c) and c[m - 1] is not None else "–" for m in marks)
        for source, c in r["best_so_far"].items()
    )
    text = [
        f"{r['strategy']} ({r['mode']}) on {len(r['sessions'])} sessions, {r['budget']} settings of "
        f"{', '.join(f'`{p}`' for p in r['space'])}, mean {name} ({'lower' if unit == 's' else 'higher'} "
        f"is better; a trial never reached counts as its length). Best found: {winner('tune')}; "
        + (f"{winner('grid')}. " if "grid" in r["best"] else "")
        + (
            f"The services' defaults: {d['value']:.3f} {unit}. "
            if (d := r["best"].get("defaults")) is not None
            else ""
        )
        + f"Best so far after {' / '.join(map(str, marks))} settings (the grid in product order, the "
        f"last range varying fastest): {curves}. Over every setting "
        f"evaluated the mean ranged {min(scores):.3f}–{max(scores):.3f} {unit}. Wall time: "
        + ", ".join(f"{src} {s:.0f} s ({r['runs_made'][src]} runs)" for src, s in r["wall_s"].items())
        + f" ({r['batch']} settings at a time).",
        "",
        made_by(r),
    ]
    return "\n".join(text)


def scene_cost(src: Source) -> str:
    off, on = src.json("latency-no-scene.json"), src.json("latency-scene.json")
    per_frame = [1e3 * r["recorder_cpu_s"] / r["frames"] for r in (off, on)]
    e2e = [r["hops"]["end_to_end"] for r in (off, on)]
    text = [
        f"What the 3D scene costs (a minute at 34 Hz each, without then with it): the recorder's CPU "
        f"{off['recorder_cpu_s']:.2f} → **{on['recorder_cpu_s']:.2f} s** ({per_frame[0]:.2f} → "
        f"{per_frame[1]:.2f} ms a frame), the recording {off['recording_mb_per_min']:.2f} → "
        f"**{on['recording_mb_per_min']:.2f} MB a minute** (unchunked, flushed per message: "
        f"`flush_s = 0`), end to end p50 / p99 {_ms(e2e[0]['p50_ms'])} / {_ms(e2e[0]['p99_ms'])} → "
        f"{_ms(e2e[1]['p50_ms'])} / {_ms(e2e[1]['p99_ms'])} ms.",
        "",
        made_by(off, on),
    ]
    return "\n".join(text)


def view(src: Source) -> str:
    r = src.json("view.json")
    v = r["with_view"]
    alone, beside = r["without_view"]["hops"]["end_to_end"], v["hops"]["end_to_end"]
    cores = r["provenance"]["machine"]["cores"]
    text = [
        f"Over {v['seconds']:.0f} s at 34 Hz (selector {r['strategy']}) the live view showed "
        f"**{v['messages_shown']} of the {v['messages_recorded']} messages** the recorder stored, with "
        f"{v['view_cpu_s_per_min']:.1f} s of CPU a minute and {v['view_peak_rss_mb']:.0f} MB at most; "
        f"its saved view grew {v['view_mb_per_min']:.1f} MB a minute. On these {cores} cores the "
        f"pipeline's end to end went from p50 {_ms(alone['p50_ms'])} / p99 {_ms(alone['p99_ms'])} ms "
        f"alone to **p50 {_ms(beside['p50_ms'])} / p99 {_ms(beside['p99_ms'])} ms** with the view "
        "beside it (the same run twice, one after the other).",
        "",
        made_by(r),
    ]
    return "\n".join(text)


LITERATURE = {  # each figure as the source states it (run/gaze_literature.md has the search behind it)
    "landing_after_onset_s": "saccade ~0.1 s before the hand's onset (Prablanc et al. 1979)",
    "landing_before_arrival_s": "0.56 s, first fixation to manipulation (Land, Mennie & Rusted 1999);"
    " 0.35 s gaze lock before touch (Wolf et al. 2021)",
    "other_points_first": "look-ahead fixations before 20 % of reaches (Mennie, Hayhoe & Sullivan 2007)",
    "visit_duration_s": "fixations 0.2–0.4 s in natural tasks",
    "precision_deg": "0.37° SD, Vive Pro Eye (Schuetz & Fiehler 2022's data)",
    "offset_deg": "1.1° mean accuracy, Vive Pro Eye (Schuetz & Fiehler 2022)",
    "dropout_runs_per_s": "17 blinks a minute at rest, 0.28/s (Bentivoglio et al. 1997)",
}


def _q(d: dict[str, Any] | None, unit: str = "s", sign: bool = True) -> str:
    if not d or d.get("median") is None:
        return "–"
    f = "+.2f" if sign else ".2f"
    return f"{d['median']:{f}} ({d['p25']:{f}}, {d['p75']:{f}}) {unit}"


def eye_hand(src: Source) -> str:
    """Eye–hand timing measured in the shared recordings and in the regenerated bundled sessions,
    with the literature's figures beside them."""
    runs = [
        ("kitchen, whole movement (`fixed`)", src.json("intent-kitchen-fixed.json")),
        ("kitchen, all modes", src.json("intent-kitchen.json")),
        ("bundled synthetic (regenerated)", src.json("intent-gaze.json")),
    ]
    e = [r["eye_hand"] for _, r in runs]

    def row(name: str, key: str, cell: Callable[[dict[str, Any]], str]) -> list[str]:
        return [name, *(cell(x) for x in e), LITERATURE.get(key, "")]

    rows = [["median (quartiles)", *(label for label, _ in runs), "literature"]]
    rows += [
        row(
            "trials (landed; on it at the first sample)",
            "",
            lambda x: f"{x['trials']} ({x['landed']}; {x['on_at_start']})",
        ),
        row("landing − the hand's onset", "landing_after_onset_s", lambda x: _q(x["landing_after_onset_s"])),
        row("landing before the onset", "", lambda x: f"{100 * x['landing_before_onset']:.0f} %"),
        row(
            "the hand's arrival − landing",
            "landing_before_arrival_s",
            lambda x: _q(x["landing_before_arrival_s"]),
        ),
        row(
            "other points first: trials, visit",
            "other_points_first",
            lambda x: (
                f"{100 * x['other_points_first']['share']:.0f} %,"
                f" {_q(x['other_points_first']['duration_s'], sign=False)}"
            ),
        ),
        row("returns to the final point, a trial", "", lambda x: f"{x['returns_per_trial']:.2f}"),
        row("visit (fixation) length", "visit_duration_s", lambda x: _q(x["visit_duration_s"], sign=False)),
        row("the ray's scatter, a sample", "precision_deg", lambda x: f"{x['precision_deg']:.2f}°"),
        row(
            "offset from the point, in a visit", "offset_deg", lambda x: _q(x["offset_deg"], "°", sign=False)
        ),
        row(
            "on the goal during the reach (EM): share, σ",
            "",
            lambda x: f"{x['on_goal_model']['share']:.3f}, {x['on_goal_model']['sigma_deg']:.2f}°",
        ),
        row(
            "no gaze: samples, runs a second",
            "dropout_runs_per_s",
            lambda x: f"{100 * x['dropout_share']:.1f} %, {x['dropout_runs_per_s']:.2f}",
        ),
        row("a run without gaze", "", lambda x: _q(x["dropout_run_s"], sign=False)),
    ]
    c = e[0]["criteria"]
    note = (
        f"On a point: the gaze ray within {c['on_deg']:g}° of the direction from the head to it for"
        f" {c['dwell_s'] * 1e3:.0f} ms (dropouts under {c['bridge_s']:g} s bridged); the landing is the"
        " first such stay on the final point; on it at the first sample, it counts at that bound."
    )
    return "\n".join([markdown(rows), "", note, "", made_by(*(r for _, r in runs))])


def belief_fit(src: Source) -> str:
    """``tune --objective intent``: the fitted belief against the old defaults on each dataset,
    held out, the cockpit beside it, and STG's commitment chosen on the same reaches."""
    r = src.json("belief-fit.json")
    ref = {x["dataset"]: x for x in r["reference"]["scores"] + r["checks_reference"]}
    held = {x["dataset"]: x for x in r.get("held_out", [])}
    rows = [
        [
            "dataset",
            "trials",
            "fitted 10 % / 25 %",
            "log loss",
            "held out 10 % / 25 %",
            "the defaults then 10 % / 25 %",
        ]
    ]
    for x in r["scores"] + r["checks"]:
        h = held.get(x["dataset"])
        b = ref[x["dataset"]]
        rows.append(
            [
                x["dataset"] + ("" if x in r["scores"] else " (not fitted on)"),
                str(x["trials"]),
                f"{x['accuracy']['0.1']:.2f} / {x['accuracy']['0.25']:.2f}",
                f"{x['log_loss']:.2f}",
                "–" if h is None else f"{h['accuracy']['0.1']:.2f} / {h['accuracy']['0.25']:.2f}",
                f"{b['accuracy']['0.1']:.2f} / {b['accuracy']['0.25']:.2f}",
            ]
        )
    fitted = ", ".join(f"{k} = {v}" for k, v in r["fitted"].items())
    c = r["commitment"]
    chosen = ", ".join(f"{k} = {v:g}" for k, v in (c["chosen"] or {}).items()) or "none feasible"
    commits = [
        ["STG on", "committed right by 75 %", "wrong commits", "first right commit (median s after onset)"]
    ]
    for x in c["scores"] + c["checks"]:
        m = x["median_after_onset_s"]
        commits.append(
            [
                x["name"] + ("" if x in c["scores"] else " (not chosen on)"),
                f"{100 * x['by_75']:.0f} %",
                f"{100 * x['wrong']:.1f} %",
                "–" if m is None else f"{m:.2f}",
            ]
        )
    return "\n".join(
        [
            markdown(rows),
            "",
            f"Fitted ({r['budget']} settings, TPE, seed {r['seed']}; loss {r['loss']:.3f} against"
            f" {r['reference']['loss']:.3f} for the defaults when it ran; the objective:"
            f" {r['objective']}): {fitted}."
            " Held out: fitted again without the dataset's group (a source with and without its gaze)."
            " The gaze's share and scatter are measured, not fitted (the eye–hand table's EM row).",
            "",
            markdown(commits),
            "",
            f"STG's commitment: {chosen} ({c['rule']}).",
            "",
            made_by(r),
        ]
    )


def before_after(src: Source) -> str:
    """Tables 7–10's means, complete mode, on the bundled sessions before issue 26's gaze and
    belief (``results/eval/before-issue26-trials.csv``) and after (``trials.csv``)."""
    before, after = src.trials("before-issue26-trials.csv"), src.trials()
    parts = []
    for spec in TABLES:
        if spec.route is not None:
            continue
        old = {r[0]: r for r in table_rows(before, spec, "complete")[1:]}
        new = table_rows(after, spec, "complete")
        rows = [[f"Table {spec.number}", *(f"{m} before → after" for m in spec.metrics)]]
        for r in new[1:]:
            was = old.get(r[0])
            rows.append(
                [
                    r[0],
                    *(
                        f"{(was[i + 2] if was else '–').replace('**', '')} → {r[i + 2].replace('**', '')}"
                        for i in range(len(spec.metrics))
                    ),
                ]
            )
        parts += [markdown(rows), ""]
    parts += [markdown(detection_and_wait(src)), ""]
    parts.append(made_by(src.eval_run()))
    return "\n".join(parts)


BEFORE_AFTER_STRATEGIES = ("STE", "STF", "STG", "STGS", "STW")  # the ones that read the gaze or the belief


def _median(values: Sequence[float]) -> str:
    return f"{float(np.median(values)):.2f}" if values else "–"


def detection_and_wait(src: Source) -> list[list[str]]:
    """Per strategy that reads the gaze or the belief: Td − onset (median, complete, paper), the
    trials with a wrong commit, and the person's median wait per profile (preempt), before → after."""
    trials = {"before": src.trials("before-issue26-trials.csv"), "after": src.trials()}
    waits = {"before": src.waits("before-issue26-waits.csv"), "after": src.waits()}

    def lead(when: str, strategy: str) -> str:
        rows = [r for r in trials[when] if r["strategy"] == strategy and r["executor_mode"] == "complete"]
        return _median(
            [r["Td"] - r["onset_s"] for r in rows if r["Td"] is not None and r["onset_s"] is not None]
        )

    def wrong(when: str, strategy: str) -> str:
        rows = [r for r in trials[when] if r["strategy"] == strategy and r["executor_mode"] == "complete"]
        return f"{sum(1 for r in rows if (r['wrong_commits'] or 0) > 0)} of {len(rows)}"

    def wait(when: str, strategy: str, profile: str) -> str:
        rows = waits[when]
        return _median(
            [r["wait_s"] for r in rows if r["strategy"] == strategy and r["executor_mode"] == "preempt"
             and r["speed_profile"] == profile and r["wait_s"] is not None]
        )  # fmt: skip

    out = [["strategy", "Td − onset, median s", "trials with a wrong commit", "wait, paper (preempt)",
            "wait, iso15066 (preempt)"]]  # fmt: skip
    for st in BEFORE_AFTER_STRATEGIES:
        out.append(
            [
                st,
                f"{lead('before', st)} → {lead('after', st)}",
                f"{wrong('before', st)} → {wrong('after', st)}",
                f"{wait('before', st, 'paper')} → {wait('after', st, 'paper')}",
                f"{wait('before', st, 'iso15066')} → {wait('after', st, 'iso15066')}",
            ]
        )
    out.append(["ORC", "", "", f"{wait('after', 'ORC', 'paper')}", f"{wait('after', 'ORC', 'iso15066')}"])
    return out


def _ros_counts(r: dict[str, Any]) -> str:
    ros, bag = r["ros2_out"], r["rosbag2"]
    bag_topics = {t.split("/", 3)[-1]: n for t, n in bag["by_topic"].items()}
    same = "the same on every topic" if bag_topics == ros["by_topic"] else "**not** the same on every topic"
    undecodable = sum(ros["undecodable"].values())
    rows = [
        "| topic | ros2 adapter, decoded | rosbag2 bag, read back | recording (MCAP) |",
        "|---|---|---|---|",
    ]
    for name, n in ros["by_topic"].items():
        rows.append(f"| `{name}` | {n} | {bag_topics.get(name, 0)} | {bag['recording'].get(name, '')} |")
    return "\n".join(
        [
            f"The ros2 adapter beside them put {ros['payloads']} CDR payloads, {undecodable} that rosbags"
            f" could not decode as its topic's type; the recording exported with `hapticflow export"
            f" --rosbag2` and read back by rosbags holds {bag['messages']} messages, {same}:",
            "",
            *rows,
        ]
    )


def _lsl_run(r: dict[str, Any]) -> str:
    lat, d = r["latency_ms"], r["decisions"]
    rates = list(r["frame_rate_hz"].values())
    ref = r["session_trial_frames"]
    short = [f"trial {t}: {n} of {ref.get(t)}" for t, (n, _) in r["trial_frames"].items() if n != ref.get(t)]
    counts = "each trial's frames as many as the session's" + (f" but {', '.join(short)}" if short else "")
    n, of = d["finals_equal"], d["trials"]
    finals = f"every trial's last ({n} of {of})" if n == of else f"the last of {n} of {of} trials"
    return (
        f"the recorder saw **{r['frames_recorded']} of {r['frames_in_session']} frames and"
        f" {len(r['trials_recorded'])} of {r['trials_in_session']} trials**, {counts},"
        f" at {min(rates):.2f}–{max(rates):.2f} frames/s; from the outlet to the frame on the"
        f" bus **p50 {lat['p50']:.2f} ms, p99 {lat['p99']:.2f} ms** (max {lat['max']:.2f} ms, one machine's"
        f" clock); the decisions those of the session replayed in one process on"
        f" **{d['frames_agreeing']:.2%} of frames**, {finals}"
    )


def _streams(r: dict[str, Any]) -> str:
    n = len(r["streams"])
    return (
        "one stream" if n == 1 else f"{n} streams ({', '.join(s.rsplit('-', 1)[-1] for s in r['streams'])})"
    )


def lsl_in(src: Source) -> str:
    one, split, fast = src.json("lsl.json"), src.json("lsl-split.json"), src.json("lsl-90hz.json")
    period_ms = 1e3 / fast["rate_hz"]
    text = [
        f"Here, `{Path(one['session']).name}` played out by `hapticflow lsl-replay` as one stream into the"
        f" five processes (`--source lsl`): {_lsl_run(one)}. As three streams (`--split`: hand, head, gaze,"
        f" as a lab's devices send them), `{Path(split['session']).name}`: {_lsl_run(split)}.",
        "",
        f"At {fast['rate_hz']:g} Hz, as {_streams(fast)} at that rate"
        f" (`--rate {fast['rate_hz']:g}`: each field interpolated between the session's frames; the bridge"
        f" resamples them onto the 34 Hz grid), `{Path(fast['session']).name}`: {_lsl_run(fast)}. A frame"
        f" is then a 34 Hz tick, stamped with it: its latency holds the wait for the hand's first sample"
        f" at or after the tick, up to one of its periods ({period_ms:.1f} ms); and its values are the"
        f" motion at the tick, which a session's frames, spaced as their tracker sent them, need not be on.",
        "",
        _ros_counts(one),
        "",
        made_by(one, split, fast),
    ]
    return "\n".join(text)


RENDERERS: dict[str, tuple[tuple[str, ...], Callable[[Source], str]]] = {
    "table1": (("results/bench/gp.json",), table1),
    "table2": (tuple(f"results/bench/{n}" for n, _ in PREDICT_SETS), table2),
    "cells": (
        ("results/bench/cells.json", "results/bench/cells-regular.json", "results/bench/cells-belief.json"),
        cells,
    ),
    "timeline": (("results/bench/timeline-2-11.json",), timeline),
    "alpha": (("results/bench/alpha-readings.json",), alpha_readings),
    "intent": (
        (
            "results/bench/intent-bundled.json",
            "results/bench/intent-kinesis.json",
            "results/bench/intent-kitchen.json",
            "results/bench/intent-kitchen-hand.json",
            "results/bench/intent-kinesis-targets.json",
            "results/bench/intent-assembly-targets.json",
            "results/bench/belief.json",
        ),
        intent,
    ),
    "eye-hand": (
        (
            "results/bench/intent-kitchen-fixed.json",
            "results/bench/intent-kitchen.json",
            "results/bench/intent-gaze.json",
        ),
        eye_hand,
    ),
    "belief-fit": (("results/bench/belief-fit.json",), belief_fit),
    "before-after": (
        (
            "results/eval/before-issue26-trials.csv",
            "results/eval/trials.csv",
            "results/eval/before-issue26-waits.csv",
            "results/eval/waits.csv",
        ),
        before_after,
    ),
    "library": (("results/bench/library.json",), library),
    "eval": (("results/eval/trials.csv", "results/eval/run.json"), eval_headline),
    "wait": (("results/eval/waits.csv", "results/eval/run.json"), waits),
    "speed-profile": (
        (
            "deploy/speed_profiles/iso15066.toml",
            "results/bench/speed-guard.json",
            "results/bench/library-iso15066.json",
        ),
        speed_profile,
    ),
    "replay": (
        tuple(f"results/bench/replay-{n}.json" for n in ("acked", "acked-inflight4", "realtime")),
        replay,
    ),
    "latency": (("results/bench/latency-10min.json",), latency),
    "lsl": (
        ("results/bench/lsl.json", "results/bench/lsl-split.json", "results/bench/lsl-90hz.json"),
        lsl_in,
    ),
    "soak": (("results/bench/soak-10min.json",), soak),
    "scene": (("results/bench/latency-no-scene.json", "results/bench/latency-scene.json"), scene_cost),
    "view": (("results/bench/view.json",), view),
    "sweep": (("results/bench/sweep-local.json", "results/bench/sweep-ray.json"), sweep_cost),
    "tune": (("results/bench/tune.json",), tune_against_grid),
}


def render(text: str, root: Path = REPO, only: Sequence[str] | None = None) -> str:
    """``text`` with every generated block rewritten from its files (unknown names are refused)."""

    def block(match: re.Match[str]) -> str:
        name = match["name"]
        if name not in RENDERERS:
            raise ValueError(f"unknown generated block {name!r}; known: {', '.join(RENDERERS)}")
        if only is not None and name not in only:
            return match[0]
        files, renderer = RENDERERS[name]
        opening = (
            f"<!-- generated: {name} (from {', '.join(files)}; `hapticflow report readme` rewrites it) -->\n"
        )
        return opening + renderer(Source(root)).rstrip("\n") + "\n" + match["close"]

    return BLOCK.sub(block, text)


def blocks(text: str) -> list[str]:
    return [m["name"] for m in BLOCK.finditer(text)]


def differing(text: str, root: Path = REPO) -> list[str]:
    """The names of the blocks whose text is not what their files render."""
    fresh = {m["name"]: m[0] for m in BLOCK.finditer(render(text, root))}
    return [m["name"] for m in BLOCK.finditer(text) if fresh[m["name"]] != m[0]]
