"""The ``hapticflow`` command: a table of every command, each defined beside what it runs.

The bodies live with their parts (``dataio/commands.py``, ``evaluation/commands.py`` and
``bench_commands.py``, ``executor/commands.py``, ``recorder/commands.py``, ``viewer/commands.py``,
``tools/commands.py``) and import what they run only when they run, so ``hapticflow --help``
stays quick; this file names them, in the order ``--help`` lists them, and says how a file a
reader refuses, or a refusal to start, ends any of them.
"""

from __future__ import annotations

import sys
from typing import Any

import typer
from typer import _click  # typer's own click: the context type TyperGroup.invoke is declared with
from typer.core import TyperGroup

from services.dataio import commands as dataio
from services.dataio.errors import BadFile
from services.evaluation import bench_commands as bench
from services.evaluation import commands as evaluation
from services.executor import commands as executor
from services.recorder import commands as recorder
from services.tools import commands as tools
from services.viewer import commands as viewer


class Commands(TyperGroup):
    """Every command: a file a reader refuses is one line on stderr, ``hapticflow: <file>:
    <position>: <reason>``, and exit code 1 (what is wrong with the file, not a traceback); a
    refusal to start (``StartRefused``) is its one line and exit code 2."""

    def invoke(self, ctx: _click.Context) -> Any:
        try:
            return super().invoke(ctx)
        except Exception as err:
            # whatever refused to start loaded the runtime; --help and the rest need not load it
            refusal = sys.modules.get("services.runtime.refusal")
            if isinstance(err, BadFile):
                code = 1
            elif refusal is not None and isinstance(err, refusal.StartRefused):
                code = 2  # a private folder that is not, a listener open to the network
            else:
                raise
            typer.echo(f"hapticflow: {err}", err=True)
            raise typer.Exit(code) from None


app = typer.Typer(
    cls=Commands,
    help="hapticflow: encountered-type haptics pipeline over Zenoh.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

app.command("serve", context_settings=tools.SERVE_CONTEXT)(tools.serve)
app.command("eval")(evaluation.eval_cmd)
app.command("tune")(evaluation.tune_cmd)
app.command("export")(dataio.export_cmd)
app.command("view")(viewer.view_cmd)
app.command("foxglove-layout")(tools.foxglove_layout_cmd)
app.command("library")(executor.library_cmd)
app.command("snapshot")(executor.snapshot_cmd)
app.command("timeline")(evaluation.timeline_cmd)
app.command("predict-eval")(evaluation.predict_eval)
app.command("intent-eval")(evaluation.intent_eval)
app.command("lsl-replay")(dataio.lsl_replay_cmd)
app.command("status")(tools.status)

# the groups: each made where its commands live; two take one command from elsewhere
dataio.sessions_app.command("latency")(recorder.sessions_latency)  # the recorder's hops
evaluation.report_app.command("readme")(tools.report_readme)  # the README's tables, from results/
app.add_typer(tools.schemas_app, name="schemas")
app.add_typer(dataio.sessions_app, name="sessions")
app.add_typer(bench.bench_app, name="bench")
app.add_typer(evaluation.report_app, name="report")
app.add_typer(tools.secure_app, name="secure")


def main() -> None:
    app(prog_name="hapticflow")


if __name__ == "__main__":
    main()
