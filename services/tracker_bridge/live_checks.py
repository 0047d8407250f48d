"""A live source's samples judged across time, in plain values (no socket, no clock read here).

Each sample is judged at its arrival ``now`` (s, the bridge's monotonic clock; the kernel's
receive time where the source has it):

- **time** (``LiveClock``): ``t`` must be after the last accepted sample's (``out_of_order``) and
  may not lead its arrival by more than the stream's best lead plus ``MAX_LEAD_S``, one frame
  period (``time_jump``). The lead of a sample is ``t − now``: a tracker's clock offset less the
  network's delay, so the stream's best lead is its least-delayed sample's, and a sample claiming
  more is lying. A rejected sample moves nothing, and a sample within the bound shadows at most
  the one real sample after it: one bad ``t`` costs one sample, as a ``seq`` jump does
  (``services/runtime/seq.py``). The best lead follows the tracker's clock drift (it decays at
  ``CLOCK_DRIFT`` between samples, and rises with each accepted one). For the first ``WARMUP_S``
  of a stream the bound is ``WARMUP_LEAD_S``: its first sample may be late (a Wi-Fi link waking up);
- **rate** (``RateGate``), for a sample the clock would accept: a token bucket at the contract's
  rate, filled by the samples' own ``t`` (so a burst of samples that waited in a queue passes, and
  ``t`` cannot run ahead of the arrivals by the bound above); a sample with no token is
  ``over_rate`` (counted, not published, and the clock's line does not move);
- **re-sync**: a tracker restarted on another clock sends samples all rejected against the old
  line. A run of ``RESYNC_SAMPLES`` of them, consistent with each other (``t`` increasing, leads
  within ``WARMUP_LEAD_S``), spanning ``RESYNC_S`` of arrivals with nothing accepted meanwhile,
  becomes the line. ``MAX_RUNS`` runs are followed at once, the shortest given up for a new one,
  so stray datagrams cannot hold a real run off. Published stamps go on from the last one by the
  arrival time between: the stamps a subscriber sees never go back. A burst of forged samples
  cannot re-sync a live stream: each accepted real sample ends every run.

What the time bound cannot tell: plausible samples from an allowed sender (``udp.Senders``). It
stops a single poisoned datagram; a sender that keeps sending plausible ones is trusted.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Final

from schemas.codec import REASONS, DecodeError, Rejection
from schemas.timing import FRAME_PERIOD_S, FRAME_RATE_HZ
from services.dataio.samples import TrackerSample

# The contract's rate, with 5 % for a tracker whose clock runs fast of ours or whose samples are
# spaced unevenly (a crystal clock is within 100 ppm: the rest is the spacing).
MAX_RATE_HZ: Final = FRAME_RATE_HZ * 1.05
BURST_SAMPLES: Final = 4  # samples spaced closer than a period (a tracker's jitter) that still pass
MAX_LEAD_S: Final = FRAME_PERIOD_S  # beyond the stream's best lead: more would shadow two real samples
# A stream's first second (and a re-synced one's): its first sample may have waited for a Wi-Fi
# link to wake from power save (~0.1-0.2 s), so its lead is no best yet.
WARMUP_S: Final = 1.0
WARMUP_LEAD_S: Final = 0.25
CLOCK_DRIFT: Final = 200e-6  # two quartz clocks (±100 ppm each): the best lead decays this fast
RESYNC_S: Final = 1.0  # as a seq line re-syncs (services/runtime/seq.py): over a second ...
RESYNC_SAMPLES: Final = round(FRAME_RATE_HZ * RESYNC_S)  # ... of samples at the contract's rate
MAX_RUNS: Final = 4  # candidate runs followed at once


@dataclass
class RateGate:
    """A token bucket of ``rate_hz`` tokens per second of the samples' own time, ``burst`` at most."""

    rate_hz: float = MAX_RATE_HZ
    burst: int = BURST_SAMPLES
    _tokens: float = field(init=False)
    _last_t: float | None = None

    def __post_init__(self) -> None:
        self._tokens = float(self.burst)

    def admit(self, t: float) -> bool:
        tokens = self._tokens
        if self._last_t is not None:
            tokens = min(float(self.burst), tokens + max(t - self._last_t, 0.0) * self.rate_hz)
        if tokens < 1.0:
            return False
        self._tokens, self._last_t = tokens - 1.0, t
        return True

    def restart(self) -> None:
        """A new clock (a re-sync): its ``t`` says nothing of the old one's."""
        self._tokens, self._last_t = float(self.burst), None


@dataclass
class _Run:
    """Rejected samples consistent with each other: a candidate for a new line."""

    first_now: float
    last_t: float
    lead: float
    samples: int = 1

    def extends(self, t: float, lead: float) -> bool:
        return t > self.last_t and abs(lead - self.lead) <= WARMUP_LEAD_S


@dataclass(frozen=True)
class Accepted:
    """A sample accepted at ``stamp`` (its ``t`` on the published clock); ``restarted``: by re-sync."""

    sample: TrackerSample
    stamp: float
    restarted: bool = False


Admit = Callable[[float], bool]  # a second say on a sample the clock would accept (the rate gate)


def _always(_t: float) -> bool:
    return True


@dataclass
class LiveClock:
    """The line of a live stream's time: its last ``t``, its best lead, the stamps published."""

    last_t: float | None = None
    lead: float = 0.0  # the best lead t - now of the accepted samples, decaying at CLOCK_DRIFT
    last_now: float = 0.0
    since: float = 0.0  # when this line started (its warm-up)
    shift: float = 0.0  # published stamp = t + shift (changed by a re-sync only)
    resyncs: int = 0
    _runs: list[_Run] = field(default_factory=list)

    def check(self, sample: TrackerSample, now: float, admit: Admit = _always) -> Accepted | DecodeError:
        judged = self.judge(sample.t, now, admit)
        if isinstance(judged, DecodeError):
            return judged
        stamp, restarted = judged
        return Accepted(sample, stamp, restarted)

    def judge(self, t: float, now: float, admit: Admit = _always) -> tuple[float, bool] | DecodeError:
        """A time ``t`` that arrived at ``now``: its published stamp and whether it re-synced the
        line, or why it is rejected (any stream's clock: a tracker's samples, an LSL stream's)."""
        lead = t - now
        if self.last_t is None:
            if not admit(t):
                return _over_rate(t)
            self.last_t, self.lead, self.last_now, self.since = t, lead, now, now
            return t + self.shift, False
        best = self.lead - CLOCK_DRIFT * max(now - self.last_now, 0.0)
        bound = WARMUP_LEAD_S if now - self.since < WARMUP_S else MAX_LEAD_S
        if t <= self.last_t:
            err = DecodeError(Rejection.OUT_OF_ORDER, f"t {t!r} not after {self.last_t!r}")
        elif lead > best + bound:
            err = DecodeError(
                Rejection.TIME_JUMP,
                f"t {t!r} leads its arrival by {lead - best:.3f} s more than the stream (≤ {bound:.3f} s)",
            )
        elif not admit(t):
            return _over_rate(t)  # nothing moves: an excess sample is not the stream's line either
        else:
            self._runs.clear()  # the live stream goes on: no run beyond it re-syncs
            self.last_t, self.lead, self.last_now = t, max(best, lead), now
            return t + self.shift, False
        return self._toward_resync(t, now, err)

    def _toward_resync(self, t: float, now: float, err: DecodeError) -> tuple[float, bool] | DecodeError:
        lead = t - now
        fitting = [run for run in self._runs if run.extends(t, lead)]
        if not fitting:
            if len(self._runs) >= MAX_RUNS:
                self._runs.remove(min(self._runs, key=lambda r: r.samples))
            self._runs.append(_Run(now, t, lead))
            return err
        run = max(fitting, key=lambda r: r.samples)
        run.samples, run.last_t, run.lead = run.samples + 1, t, max(run.lead, lead)
        if run.samples < RESYNC_SAMPLES or now - run.first_now < RESYNC_S:
            return err
        assert self.last_t is not None
        last_stamp = self.last_t + self.shift
        self.shift = last_stamp + (now - self.last_now) - t  # stamps go on at the arrivals' pace
        self.last_t, self.lead, self.last_now, self.since = t, run.lead, now, now
        self._runs.clear()
        self.resyncs += 1
        return t + self.shift, True


def _over_rate(t: float) -> DecodeError:
    return DecodeError(Rejection.OVER_RATE, f"t {t!r}: over {MAX_RATE_HZ:.1f} samples a second")


@dataclass
class LiveChecks:
    """A live source's readings: a parse error becomes its ``DecodeError``; a good one is judged
    by the clock, with the rate gate's say before it moves (so junk or stale samples take no token)."""

    gate: RateGate
    clock: LiveClock

    @classmethod
    def default(cls) -> LiveChecks:
        return cls(RateGate(), LiveClock())

    def check(self, item: TrackerSample | ValueError, now: float) -> Accepted | DecodeError:
        if isinstance(item, ValueError):
            reason = getattr(item, "reason", Rejection.SCHEMA)
            detail = getattr(item, "detail", None) or str(item)  # a BadSample's, without its reason again
            return DecodeError(reason if reason in REASONS else Rejection.SCHEMA, detail)
        judged = self.clock.check(item, now, self.gate.admit)
        if isinstance(judged, Accepted) and judged.restarted:
            self.gate.restart()
            self.gate.admit(item.t)
        return judged
