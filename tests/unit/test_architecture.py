"""The package rules of ARCHITECTURE.md: no stage imports another stage; nothing imports a
``__main__``; only ``services/runtime`` imports zenoh."""

import ast
from pathlib import Path

import pytest

pytestmark = pytest.mark.unit

ROOT = Path(__file__).resolve().parents[2]
STAGES = ("tracker_bridge", "predictor", "selector", "executor", "recorder", "router")


def _imports(path: Path) -> list[str]:
    names: list[str] = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.ImportFrom) and node.module:
            names.append(node.module)
            names.extend(f"{node.module}.{a.name}" for a in node.names)  # from pkg import __main__
        elif isinstance(node, ast.Import):
            names.extend(a.name for a in node.names)
    return names


def _sources(*dirs: str) -> list[Path]:
    return sorted(p for d in dirs for p in (ROOT / d).rglob("*.py"))


def test_no_stage_imports_another_stage() -> None:
    crossing = []
    for stage in STAGES:
        for path in _sources(f"services/{stage}"):
            for name in _imports(path):
                parts = name.split(".")
                if len(parts) > 1 and parts[0] == "services" and parts[1] in STAGES and parts[1] != stage:
                    crossing.append(f"{path.relative_to(ROOT)} imports {name}")
    assert not crossing, "\n".join(crossing)


def test_nothing_imports_a_main_module() -> None:
    found = [
        f"{path.relative_to(ROOT)} imports {name}"
        for path in _sources("services", "schemas", "tests")
        for name in _imports(path)
        if name.split(".")[-1] == "__main__"
    ]
    assert not found, "\n".join(found)


def test_only_the_runtime_imports_zenoh() -> None:
    found = [
        str(path.relative_to(ROOT))
        for path in _sources("services", "schemas")
        if "services/runtime/" not in path.as_posix()
        and any(name == "zenoh" or name.startswith("zenoh.") for name in _imports(path))
    ]
    assert not found, found


def test_data_io_imports_no_stage() -> None:
    found = [
        f"{path.relative_to(ROOT)} imports {name}"
        for path in _sources("services/dataio")
        for name in _imports(path)
        if len(name.split(".")) > 1 and name.split(".")[0] == "services" and name.split(".")[1] in STAGES
    ]
    assert not found, "\n".join(found)
