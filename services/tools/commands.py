"""The commands that run or reach the services, and the tools' own: ``serve``, ``status``,
``schemas export``, ``secure ...``, ``foxglove-layout``, ``report readme``. ``services/cli.py``
puts them in its table; what each runs is imported when it runs (``hapticflow --help`` imports
none of it)."""

from __future__ import annotations

import faulthandler
import importlib
import json
import signal
from pathlib import Path
from typing import Annotated

import typer

schemas_app = typer.Typer(help="Message schemas.", no_args_is_help=True)
secure_app = typer.Typer(help="The secure profile: credentials and access control.", no_args_is_help=True)

SERVICES = ("router", "tracker_bridge", "predictor", "selector", "executor", "recorder", "ros2")
SERVE_CONTEXT = {"allow_extra_args": True, "ignore_unknown_options": True, "help_option_names": []}


def serve(
    ctx: typer.Context, service: Annotated[str, typer.Argument(help=f"One of {', '.join(SERVICES)}.")]
) -> None:
    """Run one service; the remaining flags go to its settings (try `serve predictor --help`)."""
    from services.runtime.refusal import StartRefused

    if service not in SERVICES:
        raise typer.BadParameter(f"unknown service {service!r}; known: {', '.join(SERVICES)}")
    # `kill -USR1 <pid>` prints every thread's stack to the log, even with the main thread stuck
    # in native code: how a service that will not stop is diagnosed before it is killed
    faulthandler.register(signal.SIGUSR1, all_threads=True)
    module = importlib.import_module(f"services.{service}.__main__")
    try:
        module.main(list(ctx.args))
    except StartRefused as refused:  # credentials anyone could know, a listener open to the network
        typer.echo(f"hapticflow {service}: {refused}", err=True)
        raise typer.Exit(2) from None


def status(
    cell: Annotated[str, typer.Option(help="Cell to ask.")] = "cell0",
    service: Annotated[str, typer.Option(help="Service name or *.")] = "*",
    what: Annotated[str, typer.Option(help="status or config.")] = "status",
    connect: Annotated[str | None, typer.Option(help="Router endpoint (default: the profile's).")] = None,
    zenoh_profile: Annotated[
        str,
        typer.Option(
            "--zenoh", help="Zenoh profile: client, or an identity's json5 (run/secrets/observer.json5)."
        ),
    ] = "client",
    timeout: Annotated[float, typer.Option(help="Seconds to wait for replies.")] = 3.0,
) -> None:
    """Ask services for their counters (or running settings) and print them as JSON."""
    from schemas.zenoh_cli_decoder import decode_to_dict
    from services.runtime.session import open_session

    with open_session(zenoh_profile, [connect] if connect else [], retry_s=timeout) as session:
        replies = session.get(f"hri/{cell}/{service}/{what}", timeout=timeout)
        for reply in replies:
            if reply.ok is not None:
                typer.echo(json.dumps(decode_to_dict(str(reply.ok.key_expr), reply.ok.payload.to_bytes())))
            elif reply.err is not None:
                typer.echo(f"error reply: {reply.err.payload.to_bytes()!r}", err=True)


def _cell_list(cells: str) -> list[str] | None:
    """``--cells``, split; one the access control cannot tell apart (``acl.served_cells``) is refused."""
    from services.tools.acl import served_cells

    listed = [c.strip() for c in cells.split(",") if c.strip()] or None
    try:
        served_cells(listed)
    except ValueError as err:
        raise typer.BadParameter(str(err), param_hint="--cells") from None
    return listed


@secure_app.command("credentials")
def secure_credentials(
    out: Annotated[Path, typer.Option(help="Folder for the secrets (owner-only).")] = Path("run/secrets"),
    cells: Annotated[
        str,
        typer.Option(
            help="Cells served, comma-separated (one identity per service per cell); empty: any cell."
        ),
    ] = "",
    certs: Annotated[
        str, typer.Option(help="Folder of ca.pem, router.pem, router.key as the profiles name it.")
    ] = "run/certs",
    connect: Annotated[
        str, typer.Option(help="The router endpoint the client profiles connect to.")
    ] = "tls/127.0.0.1:7448",
    listen: Annotated[str, typer.Option(help="The router's listen endpoint (TLS).")] = "tls/127.0.0.1:7448",
    router_connect: Annotated[
        list[str] | None, typer.Option(help="Another site's router to connect to (repeatable).")
    ] = None,
    secrets_path: Annotated[
        str | None, typer.Option(help="Where the profiles find this folder on the hosts (default: --out).")
    ] = None,
    rotate: Annotated[bool, typer.Option(help="New passwords for every identity.")] = False,
) -> None:
    """Generate this installation's passwords and every identity's Zenoh profile (`make credentials`)."""
    from services.tools.credentials import Layout, write_credentials

    layout = Layout(certs=certs, secrets=secrets_path or str(out), connect=connect, listen=listen,
                    router_connect=tuple(router_connect or ()))  # fmt: skip
    written = write_credentials(out, layout, _cell_list(cells), rotate=rotate)
    typer.echo(f"{out}: {', '.join(p.name for p in written)} (owner-only)")


@secure_app.command("acl")
def secure_acl(
    cells: Annotated[str, typer.Option(help="Cells served, comma-separated; empty: any cell.")] = "",
) -> None:
    """Print the router's access control for a cell list (JSON), to review it."""
    from services.tools.acl import access_control

    typer.echo(json.dumps(access_control(_cell_list(cells)), indent=2))


@schemas_app.command("export")
def schemas_export(out_dir: Path) -> None:
    """Write the JSON Schema of every message to OUT_DIR (for C#, Rust or any other peer)."""
    from schemas.export import export_json_schemas

    for path in export_json_schemas(out_dir):
        typer.echo(path)


def foxglove_layout_cmd(
    out: Annotated[Path, typer.Option(help="Layout file to write.")] = Path(
        "deploy/foxglove/hapticflow.json"
    ),
    cell: Annotated[str, typer.Option(help="The cell it shows.")] = "cell0",
) -> None:
    """A Foxglove layout (foxglove-sdk's layout API): the 3D panel on the recorder's scene and plots
    of clearance, decided point and hand height; import it in Foxglove with a recording open."""
    from services.tools.foxglove_layout import layout

    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(json.loads(layout(cell).to_json()), indent=2) + "\n")
    typer.echo(f"wrote {out}")


def report_readme(
    check: Annotated[
        bool, typer.Option("--check", help="Rewrite nothing; fail where the README differs from its files.")
    ] = False,
    readme: Annotated[Path | None, typer.Option(help="The README (default: the repository's).")] = None,
) -> None:
    """Regenerate the README's tables and figures from results/bench/*.json and results/eval/."""
    from services.stack import REPO
    from services.tools.readme import blocks, differing, render

    path = readme or REPO / "README.md"
    text = path.read_text()
    if check:
        stale = differing(text)
        if stale:
            typer.echo(f"{path}: stale generated blocks {stale}: run `hapticflow report readme`", err=True)
            raise typer.Exit(1)
        typer.echo(f"{path}: {len(blocks(text))} generated blocks agree with their files")
        return
    fresh = render(text)
    path.write_text(fresh)
    typer.echo(f"{path}: rewrote {len(blocks(fresh))} generated blocks")
