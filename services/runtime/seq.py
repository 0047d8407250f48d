"""Sequence numbers per key and publisher, that one bad message cannot poison (pure: no Zenoh).

Every stream message carries ``seq``, strictly increasing per publisher. A key has one *owner*, the
publisher of its last accepted message, and each publisher on it a *line* (its last accepted seq).
A message is judged against its publisher's line when that publisher owns the key, and against
the owner's line while the owner is live (another publisher cannot cut into a live stream):

- ``seq`` equal to the line's last: ``duplicate_seq``; lower: ``out_of_order``;
- more than ``MAX_SEQ_JUMP`` ahead: ``seq_jump``, rejected *without moving the line*, so the next
  plausible message is still accepted. ``MAX_SEQ_JUMP`` = 34 Hz × 60 s (``MAX_GAP_S``): more
  messages than a 34 Hz stream sends in the longest gap a subscriber rides through; a key silent
  for longer than that is forgotten (``expire``) and starts a fresh line;
- ahead of a live owner's line from another publisher: ``other_publisher``;
- else accepted, and the line moves to it.

A *restart* is a change of publisher identity (Zenoh's source info: the publishing entity's global
id, a new one for every process and every publisher it declares), never a value of ``seq``: once
the owner has been silent for ``TAKEOVER_S`` (a process restarts in well over a second), another
publisher may take the key over on its own line, which a new publisher starts at -1 (it counts
from 0; a first seq beyond ``MAX_SEQ_JUMP`` is a jump like any other). Such a message is accepted
with ``restarted``.

Re-synchronising after a genuine jump (a stream replayed faster than 34 Hz while this subscriber
was cut off): a run of ``RESYNC_FRAMES`` messages beyond the jump from the same publisher, each
within ``MAX_SEQ_JUMP`` after the one before, over at least ``RESYNC_S`` with nothing accepted on
the key meanwhile, moves the line (accepted with ``restarted``). A burst of forged messages cannot
do it while the real stream is live: each of its accepted messages ends the run, and a burst is
over long before ``RESYNC_S``.

The state is bounded: at most ``max_keys`` keys (the least recently accepted forgotten first) and
``MAX_PUBLISHERS_PER_KEY`` lines per key (the owner's kept); only accepted messages and takeover
attempts create any.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Final

from schemas.codec import Rejection
from schemas.timing import FRAME_RATE_HZ

STREAM_RATE_HZ: Final = FRAME_RATE_HZ  # the tracker's; every other stream answers its frames one to one
MAX_GAP_S: Final = 60.0  # the longest silence a subscriber rides through on one line
MAX_SEQ_JUMP: Final = round(STREAM_RATE_HZ * MAX_GAP_S)  # 2040 messages ahead of the line at most
TAKEOVER_S: Final = 0.5  # silence of a key's owner before another publisher may take the key over
RESYNC_FRAMES: Final = 34  # consistent messages beyond a jump before the line follows them ...
RESYNC_S: Final = 1.0  # ... spanning at least this long, with nothing accepted on the key meanwhile
MAX_PUBLISHERS_PER_KEY: Final = 4
DEFAULT_MAX_KEYS: Final = 4096

PublisherId = str | None  # "zid/eid" of the publishing entity; None: a publisher that sent no source info


class Verdict(StrEnum):
    """``check``'s verdict: accepted, or the ``Rejection`` it is (``admission.judge_seq``)."""

    ACCEPTED = "accepted"
    DUPLICATE = Rejection.DUPLICATE_SEQ.value
    OUT_OF_ORDER = Rejection.OUT_OF_ORDER.value
    JUMP = Rejection.SEQ_JUMP.value
    OTHER_PUBLISHER = Rejection.OTHER_PUBLISHER.value


@dataclass(frozen=True)
class SeqResult:
    verdict: Verdict
    against: int | None = None  # the last seq of the line the message was judged against
    restarted: bool = False  # accepted, and not continuing the line before it (takeover, re-sync)
    missing: int = 0  # accepted: seqs skipped on its line since the last accepted one

    @property
    def accepted(self) -> bool:
        return self.verdict is Verdict.ACCEPTED


@dataclass
class _Line:
    last: int  # -1: a publisher taking a key over, expected to count from 0
    run_last: int | None = None  # a run of messages beyond a jump, not accepted (yet)
    run_since: float = 0.0
    run_frames: int = 0


@dataclass
class _Key:
    owner: PublisherId
    accepted_at: float
    lines: OrderedDict[PublisherId, _Line] = field(default_factory=OrderedDict)


class SeqGuard:
    """The lines of every key a subscriber checks; ``now`` is the message's arrival time."""

    def __init__(
        self,
        max_keys: int = DEFAULT_MAX_KEYS,
        *,
        idle_s: float = MAX_GAP_S,
        max_jump: int = MAX_SEQ_JUMP,
        takeover_s: float = TAKEOVER_S,
        resync_frames: int = RESYNC_FRAMES,
        resync_s: float = RESYNC_S,
        max_publishers: int = MAX_PUBLISHERS_PER_KEY,
    ) -> None:
        if max_keys < 1 or max_publishers < 2 or max_jump < 1:
            raise ValueError("max_keys and max_jump must be at least 1, max_publishers at least 2")
        self.max_keys = max_keys
        self.idle_s = idle_s
        self.max_jump = max_jump
        self.takeover_s = takeover_s
        self.resync_frames = resync_frames
        self.resync_s = resync_s
        self.max_publishers = max_publishers
        self._keys: OrderedDict[str, _Key] = OrderedDict()  # least recently accepted first

    def __len__(self) -> int:
        return len(self._keys)

    def lines(self) -> int:
        """Publisher lines held, over every key."""
        return sum(len(k.lines) for k in self._keys.values())

    def check(self, key: str, publisher: PublisherId, seq: int, now: float) -> SeqResult:
        """Judge ``seq`` from ``publisher`` on ``key``; an accepted one moves its line."""
        state = self._keys.get(key)
        if state is None:  # nothing known: whatever it counts from, it is the stream from now on
            while len(self._keys) >= self.max_keys:
                self._keys.popitem(last=False)
            state = self._keys[key] = _Key(publisher, now)
            state.lines[publisher] = _Line(seq)
            return SeqResult(Verdict.ACCEPTED)
        if publisher == state.owner:
            return self._on_line(key, state, publisher, state.lines[publisher], seq, now, takeover=False)
        if now - state.accepted_at < self.takeover_s:  # the owner is live: the key is its
            last = state.lines[state.owner].last
            if seq == last:
                return SeqResult(Verdict.DUPLICATE, last)
            if seq < last:
                return SeqResult(Verdict.OUT_OF_ORDER, last)
            return SeqResult(Verdict.JUMP if seq > last + self.max_jump else Verdict.OTHER_PUBLISHER, last)
        line = state.lines.get(publisher)
        if line is None:
            line = state.lines[publisher] = _Line(-1)
            while len(state.lines) > self.max_publishers:  # the oldest publisher that is not the owner
                oldest = next(p for p in state.lines if p != state.owner and p != publisher)
                del state.lines[oldest]
        else:
            state.lines.move_to_end(publisher)
        return self._on_line(key, state, publisher, line, seq, now, takeover=True)

    def _on_line(
        self,
        key: str,
        state: _Key,
        publisher: PublisherId,
        line: _Line,
        seq: int,
        now: float,
        *,
        takeover: bool,
    ) -> SeqResult:
        last = line.last
        if seq == last:
            return SeqResult(Verdict.DUPLICATE, last)
        if seq < last:
            return SeqResult(Verdict.OUT_OF_ORDER, last)
        if seq <= last + self.max_jump:
            return self._accept(
                key, state, publisher, line, seq, now, restarted=takeover, missing=seq - last - 1
            )
        # beyond the jump: refused, the line stays; a long, consistent, uncontested run re-syncs it
        run = line.run_last
        if run is not None and run < seq <= run + self.max_jump and state.accepted_at <= line.run_since:
            line.run_last, line.run_frames = seq, line.run_frames + 1
        else:
            line.run_last, line.run_since, line.run_frames = seq, now, 1
        if line.run_frames >= self.resync_frames and now - line.run_since >= self.resync_s:
            return self._accept(key, state, publisher, line, seq, now, restarted=True, missing=0)
        return SeqResult(Verdict.JUMP, last)

    def _accept(
        self,
        key: str,
        state: _Key,
        publisher: PublisherId,
        line: _Line,
        seq: int,
        now: float,
        *,
        restarted: bool,
        missing: int,
    ) -> SeqResult:
        against = line.last
        line.last = seq
        line.run_last, line.run_frames = None, 0
        state.owner, state.accepted_at = publisher, now
        self._keys.move_to_end(key)
        return SeqResult(Verdict.ACCEPTED, against, restarted, missing)

    def expire(self, now: float) -> int:
        """Forget keys with nothing accepted for ``idle_s``; how many."""
        n = 0
        while self._keys:
            state = next(iter(self._keys.values()))
            if now - state.accepted_at <= self.idle_s:
                break
            self._keys.popitem(last=False)
            n += 1
        return n
