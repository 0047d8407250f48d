"""The recorder's view of sequence numbers: gaps and jumps per key and publisher (pure: no Zenoh).

The recorder keeps every valid message whatever its seq (a recording is what arrived), so it
does not reject on seq; it judges each message with the runtime's ``SeqGuard`` (the same rules the
services reject by) and counts, per key and publisher: messages, ``gaps`` (seqs skipped within a
plausible step: messages lost), ``jumps`` (``seq_jump``: implausibly far ahead; they do not move
the line, so a forged 2^64−1 does not hide the real stream's gaps), ``back`` (duplicate or lower
seq), ``other`` (another publisher cutting into a live stream) and ``restarts`` (a publisher
taking a key over). Totals are kept for the whole run; the per-publisher tallies for at most
``max_tallies`` publishers (the least recently seen folded away first, their counts staying in
the totals).
"""

from __future__ import annotations

from collections import Counter, OrderedDict
from dataclasses import dataclass

from services.runtime.seq import PublisherId, SeqGuard, SeqResult, Verdict

MAX_TALLIES = 256
REPORTED = 16  # publishers with jumps or gaps named in the status, most affected first
COUNTS = ("messages", "gaps", "jumps", "back", "other", "restarts")


@dataclass
class Tally:
    messages: int = 0
    gaps: int = 0
    jumps: int = 0
    back: int = 0
    other: int = 0
    restarts: int = 0


class SeqBook:
    def __init__(self, max_keys: int = 4096, max_tallies: int = MAX_TALLIES) -> None:
        self.guard = SeqGuard(max_keys)
        self.max_tallies = max_tallies
        self.totals: Counter[str] = Counter()
        self._tallies: OrderedDict[tuple[str, PublisherId], Tally] = OrderedDict()

    def add(self, key: str, publisher: PublisherId, seq: int, now: float) -> SeqResult:
        """Judge and count one message; the verdict says how it continues its line."""
        result = self.guard.check(key, publisher, seq, now)
        tally = self._tallies.get((key, publisher))
        if tally is None:
            tally = self._tallies[(key, publisher)] = Tally()
            while len(self._tallies) > self.max_tallies:
                self._tallies.popitem(last=False)
        else:
            self._tallies.move_to_end((key, publisher))
        tally.messages += 1
        self.totals["messages"] += 1
        counted = {
            Verdict.ACCEPTED: "gaps",
            Verdict.JUMP: "jumps",
            Verdict.DUPLICATE: "back",
            Verdict.OUT_OF_ORDER: "back",
            Verdict.OTHER_PUBLISHER: "other",
        }[result.verdict]
        n = result.missing if result.accepted else 1
        setattr(tally, counted, getattr(tally, counted) + n)
        self.totals[counted] += n
        if result.restarted:
            tally.restarts += 1
            self.totals["restarts"] += 1
        return result

    def expire(self, now: float) -> None:
        self.guard.expire(now)

    def tallies(self) -> dict[tuple[str, PublisherId], Tally]:
        return dict(self._tallies)

    def status(self) -> dict[str, float | int | str]:
        """Totals (``seq_gaps``, ``seq_jumps`` …) and the publishers with most gaps and jumps, one
        entry each: ``seq <key> <publisher>`` → ``gaps G jumps J back B other O restarts R``."""
        # called on a Zenoh thread (the status queryable) while the service thread adds: copy first
        # (one C-level copy, atomic under the GIL; iterating the live dicts is not)
        totals, tallies = dict(self.totals), list(self._tallies.items())
        out: dict[str, float | int | str] = {f"seq_{name}": totals.get(name, 0) for name in COUNTS}
        out["seq_publishers"] = len(tallies)
        affected = sorted(
            ((k, t) for k, t in tallies if t.gaps or t.jumps or t.back or t.other),
            key=lambda kt: -(kt[1].jumps + kt[1].gaps + kt[1].back + kt[1].other),
        )
        for (key, publisher), t in affected[:REPORTED]:
            out[f"seq {key} {publisher or 'anonymous'}"] = (
                f"gaps {t.gaps} jumps {t.jumps} back {t.back} other {t.other} restarts {t.restarts}"
            )
        return out
