"""The executor's cells in time: restarts, the session time now, the idle loop and when worlds are freed.

Pure: plain values in and out, the wall times (``time.monotonic`` in the service) passed in.
A UR5 cell is run between targets (``running``) until it holds; after a hold nothing happens
before a new target, which adds it again. A held cell waits in a heap, by the wall time its
worlds are freed, until its last target is ``idle_release_s`` old. In ``frames`` mode the arm
moves only to a target's stamp, so a cell leaves the loop at once (a wall-clock hold would make a
slow replay differ from a fast one) and only waits for its worlds to be freed.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass


@dataclass(frozen=True)
class Taken:
    """A cell's last target its robot took."""

    stamp: float  # session time
    frame_seq: int
    wall: float  # the wall time it was taken at


@dataclass(frozen=True)
class Arrival:
    """A new target as its cell's clock reads it, before the robot takes it."""

    restarted_from: Taken | None  # the cell's last target, if the frames started again since
    now_stamp: float | None  # ``wall``: the session time now (the last target's and the wall since)


def restarted(previous: Taken, stamp: float, frame_seq: int) -> bool:
    """A target at ``stamp`` and ``frame_seq`` comes from frames that started again: earlier frame
    lineage and session time than the previous target of its cell (a late old target would have a
    lower selector seq, which the node refuses before this)."""
    return frame_seq < previous.frame_seq and stamp < previous.stamp


class Schedule:
    """The served cells' last targets, the idle loop's cells and the heap of worlds to free."""

    def __init__(self, wall_clock: bool, idle_release_s: float) -> None:
        self.wall_clock = wall_clock  # ``clock = "wall"``: the arms also run between targets
        self.idle_release_s = idle_release_s
        self._last: dict[str, Taken] = {}
        self._running: set[str] = set()
        self._releases: list[tuple[float, str, float]] = []  # (release wall time, cell, its target's)
        self._freed = False  # worlds were freed since the freed memory was last given back

    def arrive(self, cell: str, stamp: float, frame_seq: int, wall: float) -> Arrival:
        """A target for ``cell`` at wall time ``wall``: whether its frames restarted, and
        (``wall_clock``) the session time now."""
        previous = self._last.get(cell)
        restart = previous if previous is not None and restarted(previous, stamp, frame_seq) else None
        if restart is not None:
            previous = None  # its clock is not this one's
        now = None
        if self.wall_clock and previous is not None:
            now = previous.stamp + wall - previous.wall
        return Arrival(restart, now)

    def taken(self, cell: str, stamp: float, frame_seq: int, wall: float, runs_between: bool) -> None:
        """``cell``'s robot took the target at wall time ``wall``; ``runs_between``: a robot the
        idle loop runs (a UR5)."""
        self._last[cell] = Taken(stamp, frame_seq, wall)
        if runs_between:
            self._running.add(cell)

    def running(self) -> tuple[str, ...]:
        """The cells the idle loop runs now (each then ``settle``s)."""
        return tuple(self._running)

    def session_now(self, cell: str, wall: float) -> float | None:
        """``wall_clock``: a running cell's session time at wall time ``wall`` (its last target's
        stamp and the wall since); ``frames``: None (nothing moves between targets)."""
        if not self.wall_clock:
            return None
        last = self._last[cell]
        return last.stamp + wall - last.wall

    def settle(self, cell: str, holding: bool) -> None:
        """After the idle loop ran ``cell``: held (or ``frames``), it leaves the loop and waits to
        have its worlds freed once its last target is ``idle_release_s`` old."""
        if holding or not self.wall_clock:
            self._running.discard(cell)
            taken = self._last[cell].wall
            heapq.heappush(self._releases, (taken + self.idle_release_s, cell, taken))

    def releases(self, wall: float) -> tuple[str, ...]:
        """The cells whose worlds are to be freed at wall time ``wall``: queued long enough, with
        no target since they were queued (a newer one queues them again when they hold) and not
        forgotten."""
        due: list[str] = []
        while self._releases and self._releases[0][0] <= wall:
            _, cell, taken = heapq.heappop(self._releases)
            kept = self._last.get(cell)
            if cell not in self._running and kept is not None and kept.wall == taken:
                due.append(cell)
        self._freed = self._freed or bool(due)
        return tuple(due)

    def forget(self, cell: str, had_worlds: bool) -> None:
        """``cell`` is let go (its ``releases`` entries are skipped when they come up);
        ``had_worlds``: its robot's worlds were freed with it."""
        self._last.pop(cell, None)
        self._running.discard(cell)
        self._freed = self._freed or had_worlds

    def give_back(self) -> bool:
        """Whether worlds were freed since the last call: the freed memory is to be given back
        (once per batch, not per world)."""
        freed, self._freed = self._freed, False
        return freed
