"""A saved view read back with Rerun's own reader and dataframe API (``rerun.chunk`` + DataFusion),
not with ours: what a researcher's notebook would see."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from rerun.chunk import RrdReader


def entity_paths(rrd: Path) -> set[str]:
    store = RrdReader(rrd).stream().collect()
    return {line.split()[0] for line in store.summary().splitlines() if line.strip()}


def ns(seconds: float) -> int:
    """A duration as Rerun keeps it (integer ns, rounded)."""
    return round(seconds * 1e9)


def column(rrd: Path, entity: str, component: str, index: str = "stamp") -> list[tuple[int, Any]]:
    """``(index value, the component's value)`` for every row of ``entity`` that has it, in index
    order (a duration index in integer ns)."""
    store = RrdReader(rrd).stream().collect()
    table = store.reader(index=index, contents=[entity]).to_arrow_table()
    name = f"{entity}:{component}"
    times = table.column(index).cast("int64").to_pylist()
    values = table.column(name).to_pylist()
    rows = [(t, v) for t, v in zip(times, values, strict=True) if v is not None]
    return sorted(rows, key=lambda row: row[0])


def blueprint_names(rrd: Path) -> set[str]:
    """The display names of the containers and views of the file's widest blueprint. A view sends
    one as each cell appears, each of the cells so far, so the widest is the last; the file lists
    its stores by id, not in the order they came."""
    reader = RrdReader(rrd)
    found: list[set[str]] = []
    for entry in reader.blueprints():
        table = reader.stream(store=entry).collect().reader(index="blueprint").to_arrow_table()
        names: set[str] = set()
        for name in table.column_names:
            if name.endswith(":display_name"):
                names.update(v[0] for v in table.column(name).to_pylist() if v)
        found.append(names)
    return max(found, key=len, default=set())
