"""``hapticflow bench ...``: each benchmark's command beside its ``bench_*.py``, which it imports
when it runs. Each prints its figures and, with ``--json``, writes them with their provenance."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from schemas.timing import FRAME_RATE_HZ, MAX_TRACKER_RATE_HZ, MIN_TRACKER_RATE_HZ

bench_app = typer.Typer(help="Benchmarks: print and save figures.", no_args_is_help=True)


@bench_app.command("replay")
def bench_replay(
    session: Annotated[
        Path | None, typer.Option(help="Session to replay (default: the real kinesis one).")
    ] = None,
    pacing: Annotated[
        str, typer.Option(help="acked (fastest, flow control), speedup or realtime.")
    ] = "acked",
    inflight: Annotated[int, typer.Option(help="Frames ahead of the last acknowledged one (acked).")] = 1,
    speed: Annotated[float, typer.Option(help="Speed factor for speedup.")] = 1.0,
    json_out: Annotated[Path | None, typer.Option("--json", help="Also write the figures here.")] = None,
) -> None:
    """Replay a session through the six real processes; print frames/s and per-hop latency."""
    from services.evaluation.bench_live import bench_replay as run
    from services.evaluation.bench_live import default_session
    from services.provenance import write_json

    typer.echo(write_json(run(session or default_session(), pacing, inflight, speed), json_out))


@bench_app.command("latency")
def bench_latency(
    seconds: Annotated[float, typer.Option(help="How long to run at 34 Hz.")] = 60.0,
    model: Annotated[str, typer.Option(help="Predictor model.")] = "egp",
    session: Annotated[
        Path | None, typer.Option(help="Session to loop (default: the real kinesis one).")
    ] = None,
    scene_3d: Annotated[bool, typer.Option(help="The recorder writes the 3D scene beside the data.")] = True,
    json_out: Annotated[Path | None, typer.Option("--json", help="Also write the figures here.")] = None,
) -> None:
    """The five processes at real time: per-hop and end-to-end p50/p99/max, deadline misses, and
    what recording costs (the recorder's CPU, the file's MB per minute)."""
    from services.evaluation.bench_live import bench_latency as run
    from services.provenance import write_json

    typer.echo(write_json(run(seconds, model, session, scene_3d), json_out))


@bench_app.command("view")
def bench_view(
    seconds: Annotated[float, typer.Option(help="How long to run at 34 Hz.")] = 45.0,
    strategy: Annotated[str, typer.Option(help="The selector's strategy.")] = "STG",
    session: Annotated[Path | None, typer.Option(help="Session (default: the real kinesis one).")] = None,
    screenshot: Annotated[Path | None, typer.Option(help="Then a PNG of the view (headless Rerun).")] = None,
    at: Annotated[float, typer.Option(help="--screenshot: the time cursor (stamp, s).")] = 33.4,
    keep: Annotated[Path | None, typer.Option(help="Keep the run's recording and view here.")] = None,
    json_out: Annotated[Path | None, typer.Option("--json", help="Also write the figures here.")] = None,
) -> None:
    """The live view beside the five processes at real time: messages shown of those published,
    its CPU per minute and memory, the saved view's size per minute (and a picture of it)."""
    from services.evaluation.bench_view import bench_view as run
    from services.provenance import write_json

    typer.echo(write_json(run(seconds, strategy, session, screenshot, at, keep), json_out))


@bench_app.command("soak")
def bench_soak(
    minutes: Annotated[float, typer.Option(help="How long to run at 34 Hz.")] = 10.0,
    model: Annotated[str, typer.Option(help="Predictor model.")] = "cgp",
    sample_s: Annotated[float, typer.Option(help="Seconds between samples.")] = 10.0,
    session: Annotated[
        Path | None, typer.Option(help="Session to loop (default: the real kinesis one).")
    ] = None,
    json_out: Annotated[Path | None, typer.Option("--json", help="Also write the figures here.")] = None,
) -> None:
    """The five processes at real time for minutes: RSS growth per process, e2e p99 drift, misses."""
    from services.evaluation.bench_live import bench_soak as run
    from services.provenance import write_json

    typer.echo(write_json(run(minutes, model, session, sample_s), json_out))


@bench_app.command("gp")
def bench_gp(
    json_out: Annotated[Path | None, typer.Option("--json", help="Write the figures here.")] = None,
    horizon_frac: Annotated[float, typer.Option(help="Horizon as a fraction of the window.")] = 0.15,
) -> None:
    """The paper's Table 1: time per update and log-likelihood per window, against scikit-learn."""
    from services.evaluation.bench_gp import bench, table
    from services.provenance import write_json

    result = bench(horizon_frac=horizon_frac)
    typer.echo(table(result))
    write_json(result, json_out)


@bench_app.command("belief")
def bench_belief(
    json_out: Annotated[Path | None, typer.Option("--json", help="Write the figures here.")] = None,
    cells: Annotated[list[int] | None, typer.Option("--cells", help="Cells per batch (repeatable).")] = None,
) -> None:
    """The goal belief's cost per frame when a batch of N cells' frames is updated at once."""
    from services.evaluation.bench_belief import bench, table
    from services.provenance import write_json

    result = bench(cells or [1, 10, 100])
    typer.echo(table(result))
    write_json(result, json_out)


@bench_app.command("speed-guard")
def bench_speed_guard(
    json_out: Annotated[Path | None, typer.Option("--json", help="Write the figures here.")] = None,
    steps: Annotated[int, typer.Option(help="Control periods timed.")] = 20000,
) -> None:
    """The online speed limit's cost per control period, against one forward kinematics call."""
    from services.evaluation.bench_speed_guard import bench
    from services.provenance import write_json

    result = bench(steps)
    typer.echo(json.dumps({k: v for k, v in result.items() if k != "method"}, indent=1))
    write_json(result, json_out)


@bench_app.command("cells")
def bench_cells(
    json_out: Annotated[Path | None, typer.Option("--json", help="Write the figures here.")] = None,
    seconds: Annotated[float, typer.Option(help="Seconds per step of cells.")] = 6.0,
    model: Annotated[str | None, typer.Option(help="Predictor model (default: the service's).")] = None,
    stamps: Annotated[
        str, typer.Option(help="'tracker': recorded timing jitter; 'regular': exactly 34 Hz.")
    ] = "tracker",
    goal_belief: Annotated[bool, typer.Option(help="The predictor publishes the goal belief too.")] = False,
) -> None:
    """How many cells one predictor process sustains at 34 Hz with p99 below one frame."""
    from services.evaluation.bench_cells import bench
    from services.provenance import write_json

    typer.echo(write_json(bench(seconds, model, stamps, goal_belief), json_out))


@bench_app.command("lsl")
def bench_lsl(
    session: Annotated[
        Path | None, typer.Option(help="Session to play out (default: the real kinesis one).")
    ] = None,
    split: Annotated[
        bool, typer.Option(help="Hand, head and gaze as three streams (lsl-replay --split).")
    ] = False,
    rate: Annotated[
        float,
        typer.Option(
            help="Play the tracker out at this rate (Hz): the bridge resamples it to 34 Hz.",
            min=MIN_TRACKER_RATE_HZ,
            max=MAX_TRACKER_RATE_HZ,
        ),
    ] = FRAME_RATE_HZ,
    json_out: Annotated[Path | None, typer.Option("--json", help="Also write the figures here.")] = None,
) -> None:
    """A session played out over LSL into the five processes (--source lsl) and the ros2 adapter:
    what the recorder saw, the latency from the outlet to the frame on the bus, the decisions
    against a replay, the ROS 2 payloads and the rosbag2 export counted."""
    from services.evaluation.bench_live import default_session
    from services.evaluation.bench_lsl import bench_lsl as run
    from services.provenance import write_json

    typer.echo(write_json(run(session or default_session(), split=split, rate_hz=rate), json_out))
