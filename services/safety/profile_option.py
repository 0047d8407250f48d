"""``--speed-profile``: the option ``eval`` and ``library`` read, checked before anything runs."""

from __future__ import annotations

import typer


def speed_profiles(text: str) -> list[str]:
    """``--speed-profile``'s names (or files), each one that loads; else the known ones listed."""
    from services.safety.profiles import ProfileError, load_profile

    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise typer.BadParameter("--speed-profile: give at least one profile")
    for name in names:
        try:
            load_profile(name)
        except ProfileError as err:
            raise typer.BadParameter(f"--speed-profile: {err}") from None
    return names
