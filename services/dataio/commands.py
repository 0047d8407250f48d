"""``hapticflow sessions ...`` (import, check-reach, reach-targets, generate, inspect, convert) and
``export``: recorded sessions and recordings, read and written by ``services/dataio``. The readers
are imported when a command runs. (``sessions latency`` reads the recorder's hops: it is
``services/recorder/commands.py``'s, added to this group by ``services/cli.py``.)"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from schemas.timing import FRAME_RATE_HZ, MAX_TRACKER_RATE_HZ, MIN_TRACKER_RATE_HZ
from services.dataio.errors import BadFile

sessions_app = typer.Typer(help="Recorded sessions: generate, import, inspect.", no_args_is_help=True)


@sessions_app.command("import")
def sessions_import(
    csv_file: Path,
    out: Annotated[Path, typer.Option("--out", help="The MCAP session to write.")],
    session_id: Annotated[str | None, typer.Option(help="Session id (default: the file's stem).")] = None,
    report: Annotated[Path | None, typer.Option(help="Also write the row-by-row report here.")] = None,
) -> None:
    """Import a tracker CSV (t,hand_x,hand_y,hand_z[,...]; .csv or .csv.gz) into a session file, with
    a report."""
    from services.dataio.errors import plain_stem
    from services.dataio.importer import no_samples, read_tracker_csv, write_report
    from services.dataio.sessions import write_session

    trials, rep = read_tracker_csv(csv_file)
    typer.echo(rep.to_text(limit=50))
    if report:
        write_report([rep], report)
    if not trials:
        raise no_samples(rep)
    write_session(out, session_id or plain_stem(csv_file), trials, metadata={"imported_from": csv_file.name})
    typer.echo(f"wrote {out}: {len(trials)} trial(s), {sum(len(t.samples) for t in trials)} frames")


@sessions_app.command("check-reach")
def sessions_check_reach(
    path: Path,
    fmt: Annotated[str, typer.Option("--format", help="kinesis or assembly.")] = "kinesis",
    rate: Annotated[
        float | None, typer.Option(help="Sampling rate, Hz, where the file has no time base.")
    ] = None,
    limit: Annotated[int | None, typer.Option(help="Show at most this many problems.")] = None,
    csv_out: Annotated[Path | None, typer.Option(help="Write the accepted samples as a tracker CSV.")] = None,
) -> None:
    """Read a real reach recording and print what was wrong with it, row by row."""
    from services.dataio.importer import read_assembly, read_kinesis, write_reach_csv

    if fmt == "kinesis":
        trials, rep = read_kinesis(path, rate)
    elif fmt == "assembly":
        trial, rep = read_assembly(path, rate or 30.0)
        trials = [trial]
    else:
        raise typer.BadParameter(f"unknown format {fmt!r}; known: kinesis, assembly")
    typer.echo(rep.to_text(limit=limit))
    if csv_out is not None:
        write_reach_csv(trials, csv_out)
        typer.echo(f"wrote {csv_out} (the recording's own frame and units converted to m)")


@sessions_app.command("reach-targets")
def sessions_reach_targets(
    sources: Annotated[list[Path], typer.Argument(help="Real reach recordings (one format).")],
    fmt: Annotated[str, typer.Option("--format", help="kinesis or assembly.")] = "kinesis",
    csv_out: Annotated[Path, typer.Option(help="The tracker CSV of reaches to write.")] = Path("reaches.csv"),
    points_out: Annotated[Path, typer.Option(help="The points CSV to write.")] = Path("points.csv"),
    rate: Annotated[float | None, typer.Option(help="Sampling rate, Hz, where none is recorded.")] = None,
) -> None:
    """Reaches to known targets from a recording without them: its reaches cut, their end places
    clustered into points (``services/dataio/reach_targets.py``), for ``intent-eval --points``."""
    from services.dataio.reach_targets import write_reach_dataset

    if fmt not in ("kinesis", "assembly"):
        raise typer.BadParameter(f"unknown format {fmt!r}; known: kinesis, assembly")
    made = write_reach_dataset(
        sources, "kinesis" if fmt == "kinesis" else "assembly", csv_out, points_out, rate
    )
    typer.echo(made.summary())
    typer.echo(f"wrote {csv_out} and {points_out}")


@sessions_app.command("generate")
def sessions_generate(
    out_dir: Annotated[Path, typer.Option(help="Where to write the bundled sessions.")] = Path("sessions"),
    seed: Annotated[int | None, typer.Option(help="Seed of the synthetic participants.")] = None,
) -> None:
    """Regenerate the bundled sessions (synthetic participants and the real kinesis reaches)."""
    from services.dataio.bundle import generate_bundle

    for path in generate_bundle(out_dir, seed):
        typer.echo(path)


@sessions_app.command("inspect")
def sessions_inspect(path: Path) -> None:
    """Channels and message counts of a session or recording (MCAP); of one cut short, those
    before the cut, then where it is (exit 1)."""
    from services.dataio.errors import Truncated
    from services.dataio.mcap_files import describe, read_metadata

    cuts: list[Truncated] = []
    info = describe(path, on_cut=cuts.append)
    try:
        info["metadata"] = read_metadata(path)
    except BadFile as err:  # a recording cut short has no summary section
        info["metadata"] = f"unavailable: {err.reason}"
    typer.echo(json.dumps(info, indent=2))
    if cuts:
        raise cuts[0]


@sessions_app.command("convert")
def sessions_convert(
    paths: Annotated[list[Path], typer.Argument(help="MCAP sessions or recordings (msgpack or JSON).")],
    out: Annotated[
        Path | None, typer.Option(help="Write the converted files here (default: replace each in place).")
    ] = None,
) -> None:
    """Rewrite recordings with JSON messages (what the recorder writes now, and every MCAP tool
    reads): the same topics, times, order and metadata; replaying one publishes the same bytes."""
    import os
    import tempfile

    from services.dataio.mcap_files import convert

    for path in paths:
        if out is not None:
            target = out / path.name
            out.mkdir(parents=True, exist_ok=True)
            count = convert(path, target)
        else:  # beside it, then moved over it: a failure leaves the original whole
            fd, tmp = tempfile.mkstemp(suffix=".mcap", dir=path.parent)
            os.close(fd)
            try:
                count = convert(path, tmp)
                os.replace(tmp, path)
            finally:
                Path(tmp).unlink(missing_ok=True)
            target = path
        typer.echo(f"{path} -> {target}: {count} messages")


def export_cmd(
    recording: Annotated[Path, typer.Argument(help="A recording or session (MCAP).")],
    parquet: Annotated[
        Path | None, typer.Option("--parquet", help="Folder for one parquet file per stream.")
    ] = None,
    rosbag2: Annotated[
        Path | None,
        typer.Option("--rosbag2", help="New folder for a rosbag2 bag (MCAP storage, CDR, metadata.yaml)."),
    ] = None,
    library: Annotated[
        Path | None,
        typer.Option(
            help="The trajectory library for the bag's segments (default: run/cache/trajectories-"
            "<the recording's speed profile>.npz, else trajectories-paper.npz, as `hapticflow"
            " library` links them; neither: none)."
        ),
    ] = None,
) -> None:
    """A recording as tables (one parquet file per stream, one row per message, typed columns:
    ``services.dataio.tables.read_tables`` reads them as polars dataframes) and/or as a rosbag2
    bag (ROS 2's standard types and hapticflow_msgs, read by ``ros2 bag`` and rosbags). Of a
    recording cut short: the messages before the cut, then where it is (exit 1); in a bag, of
    one with undecodable messages: every other message, then the first one's position (exit 1)."""
    from services.dataio.errors import Truncated

    if parquet is None and rosbag2 is None:
        raise typer.BadParameter("give --parquet FOLDER, --rosbag2 FOLDER or both")
    if rosbag2 is not None:  # before any parquet file is written
        from services.dataio.rosbag2_export import refuse_existing

        try:
            refuse_existing(rosbag2)
        except FileExistsError as exc:
            raise typer.BadParameter(str(exc)) from None
    cuts: list[Truncated] = []
    unwritten: BadFile | None = None  # the bag's first undecodable message, its count said
    if parquet is not None:
        from services.dataio.tables import export_parquet

        for stream, path in export_parquet(recording, parquet, on_cut=cuts.append).items():
            typer.echo(f"{stream}: {path}")
    if rosbag2 is not None:
        from services.dataio.rosbag2_export import default_library, export_rosbag2

        chosen = None
        if library is None:
            library, chosen = default_library(recording)
        try:
            result = export_rosbag2(recording, rosbag2, library=library, on_cut=cuts.append)
        except FileExistsError as exc:
            raise typer.BadParameter(str(exc)) from None
        for line in ([chosen] if chosen else []) + result.lines():
            typer.echo(line)
        if (bad := result.undecodable) is not None:
            n = result.skipped["undecodable"]
            unwritten = BadFile(bad.path, bad.position, f"{bad.reason} ({n} undecodable, not in the bag)")
    if cuts:
        cut = cuts[0]
        kept = "what came before it is written" if cut.messages else "nothing written"
        raise BadFile(cut.path, cut.position, f"{cut.reason} ({kept})")
    if unwritten is not None:
        raise unwritten


def lsl_replay_cmd(
    session: Annotated[Path, typer.Argument(help="A recorded session (MCAP).")],
    prefix: Annotated[
        str, typer.Option(help="Stream names: PREFIX-tracker (or -hand, -head, -gaze) and PREFIX-trials.")
    ] = "hapticflow",
    split: Annotated[
        bool, typer.Option(help="Hand, head and gaze as three streams, as devices send them.")
    ] = False,
    wait: Annotated[float, typer.Option(help="Seconds to wait for every stream to have a consumer.")] = 30.0,
    rate: Annotated[
        float,
        typer.Option(
            help="Send at this rate (Hz), each field interpolated between the frames.",
            min=MIN_TRACKER_RATE_HZ,
            max=MAX_TRACKER_RATE_HZ,
        ),
    ] = FRAME_RATE_HZ,
) -> None:
    """Play a session out as Lab Streaming Layer streams at its own rate (or ``--rate``'s): the
    tracker's fields (labelled channels, LSL's clock) and the trials as JSON markers, for
    LabRecorder or ``serve tracker_bridge --source lsl``."""
    from services.dataio.lsl_replay import play

    try:
        played = play(session, prefix=prefix, split=split, wait_s=wait, say=typer.echo, rate_hz=rate)
    except ValueError as exc:  # a NaN rate, or a session whose frames cannot be sent at it
        typer.echo(f"lsl-replay: {exc}", err=True)
        raise typer.Exit(2) from exc
    lag = sorted(played.push_lag_s)
    p99 = lag[min(len(lag) - 1, round(0.99 * (len(lag) - 1)))] if lag else 0.0
    typer.echo(
        f"done: {played.samples} samples a stream, {played.markers} markers;"
        f" pushed late by p99 {p99 * 1e3:.2f} ms"
    )
