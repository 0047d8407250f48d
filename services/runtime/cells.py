"""Per-cell settings and per-cell state of services serving many cells (pure: no Zenoh).

A service serving ``*`` may set something per cell by name pattern (``for_cell``), and keeps
state per cell it serves: ``CellMap`` bounds that state. At most ``max_cells`` cells are held; a
cell beyond them is refused (its message is rejected, reason ``cell_limit``, and counted) until a
held one has had no message for ``idle_s`` and is forgotten (``expire``, oldest first). The clock
is the caller's (``time.monotonic()`` in the services), so the logic is testable as is.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Iterator, Mapping
from fnmatch import fnmatchcase
from typing import Generic, TypeVar

T = TypeVar("T")
V = TypeVar("V")


def for_cell(cell: str, by_pattern: Mapping[str, T], default: T) -> T:
    """The value of the first pattern (fnmatch, case-sensitive) that ``cell`` matches, else ``default``."""
    return next((value for pattern, value in by_pattern.items() if fnmatchcase(cell, pattern)), default)


class CellMap(Generic[V]):
    """A value per cell for at most ``max_cells`` cells, each forgotten after ``idle_s`` unused.

    ``admit`` touches a held cell or makes room for a new one (``make()`` builds its value); it
    refuses a new cell while ``max_cells`` cells are held and none of them has been idle for
    ``idle_s`` (those it forgets on the way are returned by the next ``expire``). Cells are kept
    in the order of their last touch, so ``expire`` costs only the cells it forgets.
    """

    def __init__(self, max_cells: int, idle_s: float) -> None:
        if max_cells < 1 or idle_s <= 0:
            raise ValueError(f"max_cells {max_cells} must be at least 1 and idle_s {idle_s} positive")
        self.max_cells = max_cells
        self.idle_s = idle_s
        self._cells: OrderedDict[str, tuple[float, V]] = OrderedDict()  # least recently touched first
        self._expired: list[tuple[str, V]] = []  # forgotten by admit, not yet handed out by expire
        self.refused = 0  # admissions refused: the map was full of live cells
        self.expired = 0  # cells forgotten for being idle

    def admit(self, cell: str, now: float, make: Callable[[], V]) -> bool:
        """Touch ``cell`` (created with ``make()`` if there is room); False: refused, map full."""
        held = self._cells.get(cell)
        if held is not None:
            self._cells[cell] = (now, held[1])
            self._cells.move_to_end(cell)
            return True
        if len(self._cells) >= self.max_cells:
            self._expired.extend(self._forget_idle(now))
            if len(self._cells) >= self.max_cells:
                self.refused += 1
                return False
        self._cells[cell] = (now, make())
        return True

    def has_room(self, cell: str, now: float) -> bool:
        """Whether ``admit`` would take ``cell`` now (it changes nothing): to refuse a message for
        a cell beyond the cap before spending anything on it."""
        if cell in self._cells or len(self._cells) < self.max_cells:
            return True
        touched, _ = next(iter(self._cells.values()))
        return now - touched > self.idle_s

    def expire(self, now: float) -> list[tuple[str, V]]:
        """The cells idle for more than ``idle_s``, forgotten now (or by ``admit`` since the last
        call), oldest first, with their values."""
        out, self._expired = self._expired, []
        out.extend(self._forget_idle(now))
        return out

    def _forget_idle(self, now: float) -> list[tuple[str, V]]:
        out: list[tuple[str, V]] = []
        while self._cells:
            cell, (touched, value) = next(iter(self._cells.items()))
            if now - touched <= self.idle_s:
                break
            del self._cells[cell]
            out.append((cell, value))
        self.expired += len(out)
        return out

    def get(self, cell: str) -> V | None:
        held = self._cells.get(cell)
        return None if held is None else held[1]

    def __getitem__(self, cell: str) -> V:
        return self._cells[cell][1]

    def pop(self, cell: str) -> V | None:
        held = self._cells.pop(cell, None)
        return None if held is None else held[1]

    def __contains__(self, cell: object) -> bool:
        return cell in self._cells

    def __len__(self) -> int:
        return len(self._cells)

    def __iter__(self) -> Iterator[str]:
        return iter(list(self._cells))
