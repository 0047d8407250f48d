"""A replay plan: many trials side by side, each in a cell of its own (the evaluation's input).

Each run replays one trial of one session into its cell, its last frame held ``settle_s`` more
(``sessions.trial_events``). At most ``lanes`` runs go at once, frame by frame in turn; a lane
whose run ends takes the next. Pure: session files in, (cell, outgoing message) pairs out.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field

from services.dataio.sessions import SessionFile, trial_events
from services.tracker_bridge.core import Outgoing, Replay


class PlanRun(BaseModel):
    model_config = ConfigDict(extra="forbid")
    cell: str = Field(pattern=r"^[A-Za-z0-9_\-]+$")
    session: Path
    trial: int = Field(ge=0)


class ReplayPlan(BaseModel):
    model_config = ConfigDict(extra="forbid")
    settle_s: float = Field(default=0.0, ge=0, description="Hold each trial's last frame this long.")
    lanes: int = Field(default=100, ge=1, description="Runs replayed at once.")
    runs: list[PlanRun]

    def check_cells(self) -> None:
        cells = [r.cell for r in self.runs]
        if len(set(cells)) != len(cells):
            twice = sorted({c for c in cells if cells.count(c) > 1})
            raise ValueError(f"a plan's cells must be distinct; repeated: {twice[:5]}")


def interleave(plan: ReplayPlan, sessions: Mapping[Path, SessionFile]) -> Iterator[tuple[str, Outgoing]]:
    """Every run's messages, ``lanes`` runs at a time, one message of each active run in turn."""
    plan.check_cells()
    pending = iter(plan.runs)
    active: list[tuple[str, Iterator[Outgoing]]] = []

    def start_next() -> bool:
        run = next(pending, None)
        if run is None:
            return False
        events = trial_events(sessions[run.session], run.trial, plan.settle_s)
        active.append((run.cell, Replay(run.cell).run(events)))
        return True

    while len(active) < plan.lanes and start_next():
        pass
    while active:
        still: list[tuple[str, Iterator[Outgoing]]] = []
        for cell, messages in active:
            out = next(messages, None)
            if out is None:
                continue
            yield cell, out
            still.append((cell, messages))
        active = still
        while len(active) < plan.lanes and start_next():
            pass
