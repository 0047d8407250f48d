"""``hapticflow view``'s options; its body is ``command.py``'s, imported when it runs (it
imports Rerun)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


def view_cmd(
    recording: Annotated[
        Path | None,
        typer.Argument(help="A run's recording, or a bare session (shown through the services' cores)."),
    ] = None,
    connect: Annotated[
        str | None, typer.Option(help="Live (no RECORDING): the router endpoint (default: the profile's).")
    ] = None,
    zenoh_profile: Annotated[
        str, typer.Option("--zenoh", help="Live: Zenoh profile, or an identity's json5 (secure profile).")
    ] = "client",
    save: Annotated[Path | None, typer.Option(help="Write the view to this .rrd file, headless.")] = None,
    viewer: Annotated[
        str | None, typer.Option(help="Send to a running Rerun viewer (rerun+http://HOST:9876/proxy).")
    ] = None,
    web: Annotated[bool, typer.Option(help="Serve Rerun's web viewer (port --web-port) instead.")] = False,
    bind: Annotated[
        str,
        typer.Option(
            help="Where the native or web viewer listens. Beyond loopback (0.0.0.0, a LAN address) anyone"
            " who reaches it sees every cell's live data and can push data to it: said when it starts."
        ),
    ] = "127.0.0.1",
    grpc_port: Annotated[int, typer.Option(help="The viewer's data server (gRPC) port.")] = 9876,
    web_port: Annotated[int, typer.Option(help="--web: the web viewer's port.")] = 9090,
    seconds: Annotated[
        float | None, typer.Option(help="Stop after this long (live: following; a file with --web: serving).")
    ] = None,
    scene: Annotated[Path | None, typer.Option(help="Scene TOML (default: the bundled cockpit).")] = None,
    strategy: Annotated[str, typer.Option(help="A bare session: the selector's strategy.")] = "STD",
    screenshot: Annotated[
        Path | None,
        typer.Option(help="With --save: then a PNG of the view at --at, from a headless Rerun viewer."),
    ] = None,
    at: Annotated[float, typer.Option(help="--screenshot: the time cursor (stamp, s).")] = 0.0,
) -> None:
    """The cell in Rerun: the UR5 from its URDF posed by every robot state, the hand and its trail,
    the prediction with its 2-sigma ellipsoid, the goal belief, the target, the safe points and the
    person; clearance, decisions and per-hop latency on the session's timeline. One tab per cell.
    Without --save/--viewer/--web it spawns the native viewer. SIGINT, SIGTERM or --seconds end it."""
    from services.viewer.command import ViewRequest, run_view
    from services.viewer.servers import ViewerFailed
    from services.viewer.sinks import Sink

    if recording is not None and connect is not None:
        raise typer.BadParameter("give a RECORDING or --connect (live), not both")
    if screenshot is not None and save is None:
        raise typer.BadParameter("--screenshot takes the view --save writes")
    sink = Sink(save, viewer, web, bind, grpc_port, web_port)
    request = ViewRequest(sink, recording, connect, zenoh_profile, seconds, scene, strategy, screenshot, at)
    try:
        run_view(request, lambda line: typer.echo(line, err=True))
    except ViewerFailed as failed:
        typer.echo(f"hapticflow view: {failed}", err=True)
        raise typer.Exit(1) from None
