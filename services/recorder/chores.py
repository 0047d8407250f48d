"""When the recorder flushes its file, sweeps idle trials and gives freed memory back: the times on
the monotonic clock, passed in (no clock read here)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class Chores:
    flush_s: float  # 0: every message is flushed as it is written, no periodic flush
    trial_idle_s: float
    last_flush: float
    next_sweep: float = 0.0
    freed: bool = False  # state let go of since the last sweep: its memory goes back once per sweep

    def sweep_due(self, now: float) -> bool:
        """Sweep for expired trials at least once a second, and 4 times per ``trial_idle_s``."""
        if now < self.next_sweep:
            return False
        self.next_sweep = now + min(1.0, self.trial_idle_s / 4)
        return True

    def free_due(self) -> bool:
        """After a sweep: whether state went since the last (then memory is given back, once)."""
        freed, self.freed = self.freed, False
        return freed

    def flush_due(self, now: float) -> bool:
        if self.flush_s <= 0 or now - self.last_flush < self.flush_s:
            return False
        self.last_flush = now
        return True
