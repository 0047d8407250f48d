"""The environment is the locked one: every package of requirements.lock at its version, no other."""

from __future__ import annotations

import re
import sys
from importlib import metadata
from pathlib import Path

import pytest

from services.stack import REPO

pytestmark = pytest.mark.unit
LOCK = REPO / "requirements.lock"
PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s;\\]+)", re.MULTILINE)
# the installer itself (the venv's own) and the project, installed editable from its checkout
NOT_LOCKED = {"pip", "hapticflow"}


def _name(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def locked(text: str) -> dict[str, str]:
    return {_name(name): version for name, version in PIN.findall(text)}


def installed() -> dict[str, str]:
    found = {_name(d.metadata["Name"]): d.version for d in metadata.distributions()}
    return {name: version for name, version in found.items() if name not in NOT_LOCKED}


def test_lock_pins_every_direct_dependency() -> None:
    pins = locked(LOCK.read_text())
    for requirement in metadata.requires("hapticflow") or []:
        name = _name(re.split(r"[<>=!~;\[ ]", requirement, maxsplit=1)[0])
        assert name in pins, f"{requirement!r} of pyproject.toml is not in {LOCK.name}: run make lock"


@pytest.mark.skipif(
    Path(sys.prefix).resolve() != (REPO / ".venv").resolve(),
    reason=f"runs only in the project's own .venv (make install), not in {sys.prefix}",
)
def test_the_venv_holds_exactly_the_locked_versions() -> None:
    pins, have = locked(LOCK.read_text()), installed()
    wrong = {n: (have[n], v) for n, v in pins.items() if n in have and have[n] != v}
    assert not wrong, f"installed != locked (installed, locked): {wrong}"
    assert not set(pins) - set(have), f"locked but not installed: {sorted(set(pins) - set(have))}"
    assert not set(have) - set(pins), f"installed but not locked: {sorted(set(have) - set(pins))}"


def test_lock_parser_reads_pins_with_markers_and_hashes() -> None:
    text = "numpy==2.4.6 ; python_full_version < '3.12' \\\n    --hash=sha256:ab\n    # via x\n"
    text += "Foo_Bar==1.0 \\\n"
    assert locked(text) == {"numpy": "2.4.6", "foo-bar": "1.0"}
