"""The package rules of ARCHITECTURE.md: no stage imports another stage; nothing imports a
``__main__``; only ``services/runtime`` imports zenoh."""

import ast
from pathlib import Path

import pytest

pytestmark = pytest.mark.unit

ROOT = Path(__file__).resolve().parents[2]
STAGES = ("tracker_bridge", "predictor", "selector", "executor", "recorder", "router", "ros2")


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


# -- the import graph of services/ and schemas/: every import, at module level or in a function --

PACKAGES = ("services", "schemas")


def _module_files() -> dict[str, Path]:
    """Every module by its dotted name (a package by its own, for its ``__init__.py``)."""
    modules = {}
    for path in _sources(*PACKAGES):
        parts = path.relative_to(ROOT).with_suffix("").parts
        modules[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return modules


def _imported(module: str, path: Path, node: ast.ImportFrom) -> str:
    """The module a ``from ... import`` reads from, its dots resolved."""
    if not node.level:
        return node.module or ""
    package = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
    base = package[: len(package) - node.level + 1]
    return ".".join([*base, node.module] if node.module else base)


def _re_exports(modules: dict[str, Path]) -> dict[str, dict[str, str]]:
    """Per package, the names its ``__init__`` imports from a module of ours (``from
    services.runtime.node import Node``): importing one of them from the package depends on that
    module, not on the package's other re-exports."""
    found: dict[str, dict[str, str]] = {}
    for module, path in modules.items():
        if path.name != "__init__.py":
            continue
        for node in ast.parse(path.read_text(), str(path)).body:
            if isinstance(node, ast.ImportFrom):
                source = _imported(module, path, node)
                for alias in node.names:
                    target = f"{source}.{alias.name}" if f"{source}.{alias.name}" in modules else source
                    if target in modules:
                        found.setdefault(module, {})[alias.asname or alias.name] = target
    return found


def _import_graph() -> dict[str, set[str]]:
    """Which of our modules each imports. ``from pkg import name`` is ``pkg.name`` where that is a
    module, the module a package's ``__init__`` took ``name`` from where it re-exports it, else
    ``pkg`` itself; importing a submodule does not count as importing its package's ``__init__``
    (Python runs it first, but it imports nothing back unless it re-exports)."""
    modules = _module_files()
    re_exports = _re_exports(modules)
    graph: dict[str, set[str]] = {}
    for module, path in modules.items():
        targets: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.ImportFrom):
                source = _imported(module, path, node)
                for alias in node.names:
                    sub = f"{source}.{alias.name}"
                    targets.add(sub if sub in modules else re_exports.get(source, {}).get(alias.name, source))
            elif isinstance(node, ast.Import):
                targets.update(alias.name for alias in node.names)
        graph[module] = {t for t in targets if t in modules and t != module}
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """One shortest cycle through each group of modules that reach each other (Tarjan's strongly
    connected components, then a breadth-first search inside each)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    groups: list[set[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = {stack.pop()}
            while v not in group:
                group.add(stack.pop())
            if len(group) > 1:
                groups.append(group)

    for v in sorted(graph):
        if v not in index:
            visit(v)
    cycles = []
    for group in groups:
        start = min(group)
        paths = {start: [start]}
        queue = [start]
        while queue:
            v = queue.pop(0)
            for w in sorted(graph[v] & group):
                if w == start:
                    cycles.append([*paths[v], start])
                    queue = []
                    break
                if w not in paths:
                    paths[w] = [*paths[v], w]
                    queue.append(w)
    return cycles


def test_the_import_graph_sees_imports_in_functions_and_through_packages() -> None:
    """What the cycle tests read: an import inside a function, ``from pkg import module``, and a
    name a package's ``__init__`` re-exports (resolved to where it is defined)."""
    graph = _import_graph()
    assert "services.dataio.importer" in graph["services.dataio.sessions"]  # in _csv_session
    assert "services.predictor.gp.models" in graph["services.predictor.core"]  # in make_model
    assert "schemas.keys" in graph["services.dataio.sessions"]  # from schemas import keys
    assert "services.runtime.node" in _re_exports(_module_files())["services.runtime"].values()


def test_no_two_modules_import_each_other() -> None:
    graph = _import_graph()
    pairs = sorted({tuple(sorted((a, b))) for a in graph for b in graph[a] if a in graph[b]})
    assert not pairs, "\n".join(f"{a} <-> {b}" for a, b in pairs)


def test_no_import_cycle() -> None:
    cycles = _cycles(_import_graph())
    assert not cycles, "\n".join(" -> ".join(c) for c in cycles)


def test_the_kinematics_imports_nothing_of_the_executor() -> None:
    """The UR5 model is below the executor (which drives it) and the recorder (which draws it)."""
    graph = _import_graph()
    found = [
        f"{module} imports {target}"
        for module, targets in sorted(graph.items())
        if module.startswith("services.kinematics")
        for target in sorted(targets)
        if target == "services.executor" or target.startswith("services.executor.")
    ]
    assert not found, "\n".join(found)


def test_the_cli_is_a_thin_table() -> None:
    """``services/cli.py`` names the commands; their options and bodies live beside what they run
    (``*/commands.py``): under 200 lines, no command defined in it, no function over 15 lines but
    ``main``."""
    path = ROOT / "services/cli.py"
    text = path.read_text()
    assert len(text.splitlines()) < 200, f"{path.name}: {len(text.splitlines())} lines"
    tree = ast.parse(text, str(path))
    functions = [n for n in ast.walk(tree) if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef)]
    long = [
        f"{f.name}: {f.end_lineno - f.lineno + 1} lines"
        for f in functions
        if f.name != "main" and f.end_lineno is not None and f.end_lineno - f.lineno + 1 > 15
    ]
    assert not long, long
    decorated = [f.name for f in functions if f.decorator_list]
    assert not decorated, f"commands defined in cli.py: {decorated}"
    options = [
        f"line {n.lineno}"
        for n in ast.walk(tree)
        if isinstance(n, ast.Attribute) and n.attr in ("Option", "Argument")
    ]
    assert not options, f"a command's options in cli.py: {options}"
