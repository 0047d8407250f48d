"""The evaluations' commands: ``eval`` (its run is ``command.py``'s), ``tune``, ``timeline``,
``predict-eval``, ``intent-eval`` and ``report eval`` / ``report compare-trials``. What each runs
is imported when it runs."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, cast

import typer

from services.safety.profile_option import speed_profiles

if TYPE_CHECKING:
    from services.evaluation.sweep.backends import Backend

report_app = typer.Typer(help="Reports generated from results/.", no_args_is_help=True)


def _names(text: str | None, known: tuple[str, ...], what: str) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()] if text else list(known)
    bad = [n for n in names if n not in known]
    if bad:
        raise typer.BadParameter(f"unknown {what} {bad}; known: {', '.join(known)}")
    return names


def _sweep_backend(name: str, workers: int | None, address: str | None) -> Backend:
    """Where eval --sweep's and tune's runs go: ``local`` or ``ray`` (``--address`` only with ray)."""
    from services.evaluation.sweep.backends import BACKENDS, backend

    if name not in BACKENDS:
        raise typer.BadParameter(f"--backend {name!r}: one of {', '.join(BACKENDS)}")
    if address is not None and name != "ray":
        raise typer.BadParameter("--address is for --backend ray")
    return backend(name, workers, address)


def eval_cmd(
    sessions: Annotated[
        list[Path] | None, typer.Argument(help="Session files, MCAP or tracker CSV (default: all bundled).")
    ] = None,
    strategies: Annotated[str | None, typer.Option(help="Comma-separated (default: all).")] = None,
    executor_mode: Annotated[
        str | None, typer.Option(help="complete, preempt or both comma-separated (default: both).")
    ] = None,
    out: Annotated[Path, typer.Option(help="Report folder.")] = Path("results/eval"),
    in_process: Annotated[
        bool, typer.Option("--in-process", help="Only the chained cores, no processes.")
    ] = False,
    sweep: Annotated[
        list[str] | None,
        typer.Option(
            help="NAME=V1,V2 (r, alpha, alpha_on, r2_from, commit_p, release_p, commit_rest_max,"
            " hold_rest_p, safety_weight, stgs_safety_weight, wait_keep_m, speed_profile, window,"
            " horizon); repeat for a grid. In-process."
        ),
    ] = None,
    json_out: Annotated[Path | None, typer.Option("--json", help="Also write every trial here.")] = None,
    workers: Annotated[
        int | None, typer.Option(help="In-process worker processes (default: one per core).")
    ] = None,
    figures: Annotated[bool, typer.Option(help="Draw the figures.")] = True,
    processes: Annotated[
        str,
        typer.Option(
            help="Through the five processes too: 'all' runs, a 'sample' (every strategy and mode on"
            " the first session's first 4 trials) or 'none'; every run goes in-process, compared trial"
            " by trial."
        ),
    ] = "all",
    backend: Annotated[
        str, typer.Option(help="--sweep: 'local' (this machine's worker processes) or 'ray' (a Ray cluster).")
    ] = "local",
    address: Annotated[
        str | None,
        typer.Option(
            help="--backend ray: 'auto' (the cluster `ray start` joined) or HOST:PORT; none: a local Ray."
        ),
    ] = None,
    store: Annotated[
        Path | None, typer.Option(help="--sweep: where finished runs are kept (default: OUT/store).")
    ] = None,
    fresh: Annotated[bool, typer.Option(help="--sweep: run everything again, ignoring the store.")] = False,
    speed_profile: Annotated[
        str,
        typer.Option(
            help="paper (Table 3, the default), iso15066 (ISO/TS 15066), a profile .toml file, or several"
            " comma-separated (each in-process; the processes run the first)."
        ),
    ] = "paper",
) -> None:
    """Every strategy over every session through the five processes and in-process; a report.
    With --sweep: every setting, in-process, on this machine or a Ray cluster, resumable."""
    from services.evaluation.command import Processes, run_eval
    from services.evaluation.runs import ALL_STRATEGIES, MODES

    chosen = _names(strategies, ALL_STRATEGIES, "strategies")
    modes = _names(executor_mode, MODES, "executor modes")
    profiles = speed_profiles(speed_profile)
    paths = list(sessions or [])
    if not sweep and (backend != "local" or address or store or fresh):
        raise typer.BadParameter("--backend, --address, --store and --fresh are for --sweep")
    if sweep:  # `--sweep r=0.1,0.2 alpha=0.8,1.0`: the items after the first come as arguments
        sweep = [*sweep, *(str(p) for p in paths if "=" in p.name and not p.exists())]
        paths = [p for p in paths if not ("=" in p.name and not p.exists())]
        from services.evaluation.sweep.run import run_sweep

        runner = _sweep_backend(backend, workers, address)
        made = run_sweep(
            paths, chosen, modes, sweep, out, runner, store=store, fresh=fresh, json_out=json_out,
            make_figures=figures,
        )  # fmt: skip
        typer.echo(made.path.read_text())
        if made.failed:
            raise typer.Exit(1)  # the sweep went on and wrote everything; a script still learns of it
        return
    if processes not in ("all", "sample", "none"):
        raise typer.BadParameter(f"--processes {processes!r}: one of all, sample, none")
    result = run_eval(
        paths, chosen, modes, out, in_process, json_out, workers, figures,
        processes=cast(Processes, processes), speed_profiles=profiles,
    )  # fmt: skip
    typer.echo(Path(result["report"]).read_text())
    typer.echo(f"report: {result['report']}")
    if not result["agree"]:
        typer.echo(
            f"{len(result['differences'])} trials differ between the processes and in-process", err=True
        )
        raise typer.Exit(1)


def tune_cmd(
    sessions: Annotated[
        list[Path] | None, typer.Argument(help="Session files, MCAP or tracker CSV (default: all bundled).")
    ] = None,
    param: Annotated[
        list[str] | None,
        typer.Option(
            help="NAME=LO:HI[:STEP] (step 0.01 unless given) or NAME=A,B, NAME a --sweep setting; repeat."
        ),
    ] = None,
    strategy: Annotated[str, typer.Option(help="The strategy whose settings are searched.")] = "STG",
    executor_mode: Annotated[str, typer.Option(help="complete or preempt.")] = "complete",
    objective: Annotated[
        str,
        typer.Option(
            help="Td or Tr (mean, lower is better; never reached: the trial's length), wait (the person's"
            " wait, median, lower is better; none: the trial's length − the hand's arrival) or Dh."
        ),
    ] = "Tr",
    min_dh: Annotated[
        float | None, typer.Option(help="Feasible only with a mean prop-to-person distance Dh of this, m.")
    ] = None,
    budget: Annotated[int, typer.Option(help="Settings to evaluate.")] = 16,
    batch: Annotated[
        int | None, typer.Option(help="Settings asked for at once (default: --workers).")
    ] = None,
    seed: Annotated[int, typer.Option(help="The sampler's seed.")] = 0,
    against_grid: Annotated[
        bool, typer.Option(help="Also run the evenly spaced grid of the same budget, and compare.")
    ] = False,
    out: Annotated[Path, typer.Option(help="Report folder.")] = Path("run/tune"),
    json_out: Annotated[Path | None, typer.Option("--json", help="Also write the figures here.")] = None,
    workers: Annotated[
        int | None, typer.Option(help="Local worker processes (default: one per core).")
    ] = None,
    backend: Annotated[str, typer.Option(help="'local' or 'ray', as for eval --sweep.")] = "local",
    address: Annotated[str | None, typer.Option(help="--backend ray: 'auto' or HOST:PORT.")] = None,
    store: Annotated[
        Path | None, typer.Option(help="Where finished runs are kept (default: OUT/store).")
    ] = None,
    fresh: Annotated[bool, typer.Option(help="Run everything again, ignoring the store.")] = False,
    datasets: Annotated[
        Path, typer.Option(help="--objective intent: the reaches to fit on (a manifest).")
    ] = Path("deploy/intent/datasets.toml"),
    data: Annotated[
        Path, typer.Option(help="--objective intent: the folder the manifest's files are in.")
    ] = Path("../shared/data"),
    held_out: Annotated[
        bool, typer.Option(help="--objective intent: also fit without each group and score it.")
    ] = True,
) -> None:
    """A strategy's settings searched with Optuna's TPE instead of a grid, on eval --sweep's runs
    (its backends and store); --against-grid compares with the grid of the same budget.
    --objective intent fits the goal belief's weights on real reaches instead (SESSIONS unused:
    --datasets), and chooses STG's commitment settings on them (``belief_fit.py``)."""
    import os

    if objective == "intent":
        from services.evaluation.belief_fit import run_belief_fit
        from services.provenance import write_json

        if not param:
            raise typer.BadParameter("--param: at least one, e.g. --param gaze_weight=0.5:40:0.5")
        try:
            document = run_belief_fit(datasets, data, param, budget, seed, held_out, out / "reaches")
        except ValueError as exc:
            raise typer.BadParameter(str(exc)) from None
        target = json_out or out / "belief-fit.json"
        write_json(document, target)
        reference = cast(dict[str, float], document["reference"])
        typer.echo(
            f"fitted {document['fitted']} (loss {document['loss']:.3f}, the defaults'"
            f" {reference['loss']:.3f}); wrote {target}"
        )
        return

    from services.evaluation.runs import ALL_STRATEGIES, MODES
    from services.evaluation.sweep.score import Objective
    from services.evaluation.sweep.tune import run_tune

    if strategy not in ALL_STRATEGIES:
        raise typer.BadParameter(f"--strategy {strategy!r}: one of {', '.join(ALL_STRATEGIES)}")
    if executor_mode not in MODES:
        raise typer.BadParameter(f"--executor-mode {executor_mode!r}: one of {', '.join(MODES)}")
    if objective not in {o.value for o in Objective}:
        known = ", ".join([*(o.value for o in Objective), "intent"])
        raise typer.BadParameter(f"--objective {objective!r}: one of {known}")
    if not param:
        raise typer.BadParameter("--param: at least one, e.g. --param commit_p=0.5:0.95")
    runner = _sweep_backend(backend, workers, address)
    try:
        made = run_tune(
            list(sessions or []), strategy, executor_mode, param, out, runner, budget=budget,
            batch=batch or workers or os.cpu_count() or 1, seed=seed, objective=Objective(objective),
            min_dh=min_dh, against_grid=against_grid, store=store, fresh=fresh, json_out=json_out,
        )  # fmt: skip
    except ValueError as exc:
        raise typer.BadParameter(str(exc)) from None
    typer.echo(made.path.read_text())
    if made.failed:
        raise typer.Exit(1)


def timeline_cmd(
    session: Annotated[Path, typer.Argument(help="Session file (MCAP).")],
    trial: Annotated[int, typer.Option(help="Trial index in the session.")] = 0,
    strategy: Annotated[list[str] | None, typer.Option("--strategy", help="Strategy (repeatable).")] = None,
    json_out: Annotated[Path | None, typer.Option("--json", help="Write the timeline here.")] = None,
) -> None:
    """When each strategy changes its decided point along one trial (paper §VI-A.2)."""
    from services.evaluation.timeline import table, timeline
    from services.provenance import write_json

    result = timeline(session, trial, strategy or ["STA", "STB"])
    typer.echo(table(result))
    if json_out is not None:
        write_json(result, json_out)


def predict_eval(
    sessions: Annotated[
        list[Path], typer.Argument(help="Session files: MCAP or tracker CSV (.csv, .csv.gz).")
    ],
    model: Annotated[list[str] | None, typer.Option("--model", help="Model (repeatable).")] = None,
    window: Annotated[
        float | None, typer.Option(help="Window, s (default: the predictor's settings, 2.0 s).")
    ] = None,
    horizon: Annotated[
        list[float] | None,
        typer.Option(
            "--horizon", help="Horizon as a fraction of the window (repeatable; default: the predictor's)."
        ),
    ] = None,
    json_out: Annotated[Path | None, typer.Option("--json", help="Write the results here.")] = None,
) -> None:
    """The paper's Table 2: RMSE and MAPE at the horizon on recorded sessions."""
    from services.evaluation.chain import Chain
    from services.evaluation.predict_eval import as_json, evaluate, load_trials
    from services.predictor.core import DEFAULT_MODEL, MODELS
    from services.provenance import write_json

    models = model or ["cgp", "egp", "cv", "none"]
    unknown = [m for m in models if m not in MODELS]
    if unknown:
        raise typer.BadParameter(f"unknown model(s) {unknown}; known: {', '.join(MODELS)}")
    settings = Chain().predictor  # what the service runs with, unless the flags say otherwise
    results = evaluate(
        load_trials(sessions), models, window or settings.window_s, horizon or [settings.horizon_frac]
    )
    typer.echo("| model | horizon | RMSE (m) | MAPE (%) | n | moving RMSE (m) | moving MAPE (%) |")
    typer.echo("|---|---|---|---|---|---|---|")
    for r in results:
        typer.echo(
            f"| {r.model} | {r.horizon_frac:.3f} ({r.horizon_s:.2f} s) | {r.rmse_m:.4f} | {r.mape_pct:.2f} | "
            f"{r.n} | {r.rmse_moving_m:.4f} | {r.mape_moving_pct:.2f} |"
        )
    write_json(as_json(results, DEFAULT_MODEL), json_out)


def intent_eval(
    sessions: Annotated[
        list[Path], typer.Argument(help="Session files: MCAP or tracker CSV (.csv, .csv.gz).")
    ],
    points: Annotated[
        Path | None, typer.Option(help="Points CSV (id,x,y,z in m, the trials' frame); default: the scene's.")
    ] = None,
    method: Annotated[list[str] | None, typer.Option("--method", help="Method (repeatable).")] = None,
    json_out: Annotated[Path | None, typer.Option("--json", help="Write the results here.")] = None,
    figures: Annotated[
        Path | None, typer.Option(help="Write the accuracy and belief figures (PNG) into this folder.")
    ] = None,
    no_gaze: Annotated[bool, typer.Option(help="Read the files as if they had no gaze columns.")] = False,
) -> None:
    """How early each method knows where a reach goes: accuracy over the reach, settling, commits;
    of recordings with gaze, the eye–hand timing (when the eyes land on the target, against the
    hand's onset and arrival; visits elsewhere; the ray's noise and dropouts)."""
    from services.evaluation.chain import Chain
    from services.evaluation.intent import (
        METHODS,
        TrialDecisions,
        evaluate,
        load_intent_trials,
        read_points,
        scene_points,
        without_gaze,
    )
    from services.provenance import write_json

    methods = method or list(METHODS)
    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        raise typer.BadParameter(f"unknown method(s) {unknown}; known: {', '.join(METHODS)}")
    chain = Chain()  # the services' settings: the predictor's model, STG's commitment, the scene
    chosen = read_points(points) if points is not None else scene_points(chain.scene)
    trials = load_intent_trials(sessions, chosen)
    if no_gaze:
        trials = without_gaze(trials)
    timelines: list[TrialDecisions] = []
    result = evaluate(
        trials,
        chosen,
        methods,
        model=chain.predictor.model,
        window_s=chain.predictor.window_s,
        horizon_s=chain.horizon_s,
        goal=chain.params.goal_params(chain.params.safety_weight),
        timelines=timelines,
    )
    if figures is not None:
        from services.evaluation.intent_figures import figures as draw

        for path in draw(result, trials, timelines, chosen, figures):
            typer.echo(f"figure: {path}")
    typer.echo(f"{result['trials']} trials; accuracy at fractions of the reach")
    if result["eye_hand"] is not None:
        from services.evaluation.gaze_timing import describe

        typer.echo(describe(result["eye_hand"]))  # type: ignore[arg-type]
    typer.echo("| method | 0.1 | 0.25 | 0.5 | 0.75 | settles (median s after onset) |")
    typer.echo("|---|---|---|---|---|---|")
    settle = {s["method"]: s for s in result["settle"]}  # type: ignore[attr-defined]
    for m in methods:
        accuracy = [r["accuracy"] for r in result["results"] if r["method"] == m]  # type: ignore[attr-defined]
        median = settle[m]["median_s"]
        typer.echo(
            f"| {m} | "
            + " | ".join(f"{a:.2f}" for a in accuracy)
            + f" | {'never' if median is None else f'{median:.2f}'} |"
        )
    typer.echo(f"wrong commits (stg): {result['wrong_commit_rate']}; calibration: {result['calibration']}")
    write_json(result, json_out)


@report_app.command("eval")
def report_eval(
    out: Annotated[Path, typer.Option(help="The evaluation's folder.")] = Path("results/eval"),
) -> None:
    """Render an evaluation's report again from its trials.json and run.json (no run)."""
    from services.evaluation.command import render_report
    from services.evaluation.report import read_run, read_trials

    read_run(out / "run.json")  # what is not an evaluation's is one line, before any is written
    read_trials(out / "trials.json")
    typer.echo(f"report: {render_report(out)}")


@report_app.command("compare-trials")
def report_compare_trials(
    before: Annotated[Path, typer.Argument(help="An evaluation's trials (eval --json).")],
    after: Annotated[Path, typer.Argument(help="Another one's.")],
) -> None:
    """Whether two evaluations give the same trials: every field but latency, exactly (exit 1 if not)."""
    from services.evaluation.command import compare_trials
    from services.evaluation.report import read_trials

    a, b = read_trials(before), read_trials(after)
    differ = compare_trials(a, b)
    typer.echo(f"{len(a)} and {len(b)} trials; {len(differ)} differ (every field but latency, exactly)")
    for line in differ[:20]:
        typer.echo(f"- {line}")
    if differ:
        raise typer.Exit(1)
