"""Say a recurring thing (a warning per reason) at most once per interval, counting what was held
back, so a flood of one kind of fault stays one line every few seconds. The time is passed in."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class Throttle:
    every_s: float
    _last: dict[str, tuple[float, int]] = field(default_factory=dict)  # key → (last said, held back since)

    def due(self, key: str, now: float) -> int | None:
        """None: hold it back (counted); else say it now, with how many were held back since."""
        last, since = self._last.get(key, (-float("inf"), 0))
        if now - last < self.every_s:
            self._last[key] = (last, since + 1)
            return None
        self._last[key] = (now, 0)
        return since
