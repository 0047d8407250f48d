"""``hapticflow library`` and ``snapshot``: the executor's trajectory library and a picture of its
scene. What they run is imported when they run."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from services.safety.profile_option import speed_profiles


def library_cmd(
    scene: Annotated[Path | None, typer.Option(help="Scene TOML (default: the bundled cockpit).")] = None,
    cache: Annotated[Path | None, typer.Option(help="Cache folder (default: run/cache).")] = None,
    json_out: Annotated[Path | None, typer.Option("--json", help="Also write the figures here.")] = None,
    speed_profile: Annotated[
        str, typer.Option(help="paper, iso15066 or a profile .toml file: the limits the library keeps.")
    ] = "paper",
) -> None:
    """Build (or load from the cache) the executor's trajectory library and summarise it."""
    from schemas.scene import DEFAULT_SCENE, load_scene
    from services.executor.library import (
        DEFAULT_CACHE,
        cache_key,
        limits_for,
        link_named,
        load_or_build,
        summary,
        summary_figures,
    )
    from services.provenance import write_json

    profile = speed_profiles(speed_profile)[0]
    loaded_scene, folder = load_scene(scene or DEFAULT_SCENE), cache or DEFAULT_CACHE
    library = load_or_build(loaded_scene, folder, profile_limits := limits_for(profile))
    typer.echo(summary(library))
    if scene is None:  # what a reader of the default scene's library opens (hapticflow serve ros2)
        typer.echo(f"{link_named(folder, cache_key(loaded_scene, profile_limits), Path(profile).stem)}")
    if json_out is not None:
        write_json(summary_figures(library), json_out)


def snapshot_cmd(
    out: Annotated[Path, typer.Option("--out", help="PNG file to write.")],
    point: Annotated[int | None, typer.Option(help="Present the prop at this point.")] = 2,
    scene: Annotated[Path | None, typer.Option(help="Scene TOML (default: the bundled cockpit).")] = None,
) -> None:
    """Render the scene (robot, prop, points, safe points, partition plane, human) to a PNG."""
    from schemas.scene import DEFAULT_SCENE, load_scene
    from services.executor.snapshot import snapshot

    typer.echo(f"wrote {snapshot(load_scene(scene or DEFAULT_SCENE), out, point)}")
