"""``hapticflow sessions latency``: the per-hop latency of a run the recorder recorded
(``latency.py``). ``services/cli.py`` adds it to the ``sessions`` group."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Annotated

import typer


def sessions_latency(
    recording: Path,
    json_out: Annotated[Path | None, typer.Option("--json", help="Also write the figures here.")] = None,
) -> None:
    """Per-hop latency (p50/p99/max, ms) of a run recorded by the recorder."""
    from schemas.codec import DecodeError, decode
    from schemas.keys import parse_key
    from schemas.messages import Message
    from services.dataio.mcap_files import read_messages
    from services.recorder.latency import hop_latencies, summarise

    def messages() -> Iterator[Message]:
        for m in read_messages(recording):
            model = parse_key(m.topic).model
            if model is not None and issubclass(model, Message):
                try:
                    yield decode(m.payload, model)
                except DecodeError as err:
                    typer.echo(f"skipping a message on {m.topic}: {err}", err=True)

    figures = summarise(hop_latencies(messages()))
    text = json.dumps(figures, indent=2)
    typer.echo(text)
    if json_out:
        json_out.write_text(text + "\n")
