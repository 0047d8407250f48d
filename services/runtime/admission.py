"""Whether a subscriber admits a decoded message: its cell, then its seq (pure: no Zenoh, no clock).

``Node`` asks both of every message it decoded, before its handler sees it, and drops one refused,
counted under the verdict's ``Rejection``:

- ``judge_cell``: the message's ``cell`` must be the cell of the key it came on, and the cell
  served (unless the node serves ``*``), else ``wrong_cell``;
- ``judge_seq``: its ``seq`` against the key's publisher lines (``SeqGuard``, ``seq.py``):
  ``duplicate_seq``, ``out_of_order``, ``seq_jump`` or ``other_publisher``; or accepted, saying
  whether it begins a new line (``restarted``) and how many seqs its line skipped (``missing``).

Between the two the node admits the cell (``cell_limit``, ``cells.py``): a message refused for its
cell or by the cell limit moves no seq line.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

from schemas.codec import DecodeError, Rejection
from services.runtime.seq import MAX_SEQ_JUMP, PublisherId, SeqGuard, SeqResult, Verdict


@dataclass(frozen=True)
class Accepted:
    """Admitted. ``restarted``: its seq does not continue the line before it on its key (another
    publisher took the key over, or the line re-synced after a jump); ``missing``: the seqs its
    line skipped since the last one accepted (0 for a restart)."""

    restarted: bool = False
    missing: int = 0


@dataclass(frozen=True)
class Rejected:
    """Refused for ``reason``; ``detail`` says what of the message, for the log and the status."""

    reason: Rejection
    detail: str

    def error(self) -> DecodeError:
        return DecodeError(self.reason, self.detail)


Judgement = Accepted | Rejected
ACCEPTED: Final = Accepted()

_SEQ_REASONS: Final[dict[Verdict, Rejection]] = {
    Verdict.DUPLICATE: Rejection.DUPLICATE_SEQ,
    Verdict.OUT_OF_ORDER: Rejection.OUT_OF_ORDER,
    Verdict.JUMP: Rejection.SEQ_JUMP,
    Verdict.OTHER_PUBLISHER: Rejection.OTHER_PUBLISHER,
}


def judge_cell(cell: str, *, key: str, key_cell: str, served: str) -> Judgement:
    """A message for ``cell`` that came on ``key`` (of ``key_cell``) to a node serving ``served``."""
    if cell != key_cell or (served != "*" and cell != served):
        return Rejected(Rejection.WRONG_CELL, f"message for cell {cell!r} on {key} (serving {served!r})")
    return ACCEPTED


def judge_seq(guard: SeqGuard, key: str, publisher: PublisherId, seq: int, now: float) -> Judgement:
    """``seq`` from ``publisher`` on ``key``, arrived at ``now`` (wall time): accepted (which moves
    its line in ``guard``) or why not."""
    return seq_judgement(guard.check(key, publisher, seq, now), key, publisher, seq, guard.max_jump)


def seq_judgement(
    result: SeqResult, key: str, publisher: PublisherId, seq: int, max_jump: int = MAX_SEQ_JUMP
) -> Judgement:
    """``SeqGuard.check``'s ``result`` for ``seq`` from ``publisher`` on ``key`` as a judgement."""
    if result.accepted:
        if not result.restarted and not result.missing:
            return ACCEPTED  # the common case: nothing made per message
        return Accepted(result.restarted, result.missing)
    reason = _SEQ_REASONS[result.verdict]
    detail = f"seq {seq} after {result.against} on {key}"
    if reason is Rejection.SEQ_JUMP:
        detail += f" (more than {max_jump} ahead)"
    elif reason is Rejection.OTHER_PUBLISHER:
        detail += f" from {publisher}, while another publishes it"
    return Rejected(reason, detail)
