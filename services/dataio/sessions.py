"""Recorded sessions on disk: MCAP files with ``tracker/frame`` and ``tracker/trial`` channels.

A session holds one or more trials; each trial is announced by a ``TrialInfo`` start, followed by
its frames, and closed by a ``TrialInfo`` end that counts them. The bytes stored are exactly what
the bridge publishes on the first replay into the same cell, so a recording of a replay can be
compared with its session byte for byte.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from schemas import keys
from schemas.codec import encode
from schemas.keys import parse_key
from schemas.messages import TrackerFrame, TrialInfo
from schemas.timing import FRAME_PERIOD_S
from services.dataio.errors import BadFile, is_csv, plain_stem, refuse_truncated
from services.dataio.mcap_files import (
    McapRecording,
    RecordedMessage,
    decode_recorded,
    read_messages,
    read_metadata,
)
from services.dataio.samples import MAX_ABS_STAMP_S, SessionEvent, TrialRecord, frame_from_sample

SESSIONS_DIR = Path(__file__).resolve().parents[2] / "sessions"


@dataclass
class SessionFile:
    path: Path
    events: list[SessionEvent]
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)

    @property
    def frames(self) -> list[TrackerFrame]:
        return [e.message for e in self.events if isinstance(e.message, TrackerFrame)]

    @property
    def trials(self) -> list[TrialInfo]:
        return [
            e.message for e in self.events if isinstance(e.message, TrialInfo) and e.message.phase == "start"
        ]


def write_session(
    path: Path | str,
    session_id: str,
    trials: Sequence[TrialRecord],
    *,
    cell: str = keys.DEFAULT_CELL,
    metadata: dict[str, str] | None = None,
) -> Path:
    """Write trials back to back (session time continuous) as one MCAP session."""
    path = Path(path)
    rec = McapRecording(path)
    frame_key, trial_key = keys.TRACKER_FRAME.key(cell), keys.TRACKER_TRIAL.key(cell)
    seq, trial_seq, clock = 0, 0, 0.0
    for index, trial in enumerate(trials):
        if not trial.samples:
            raise ValueError(f"trial {index} of {session_id} has no samples")
        t0 = trial.samples[0].t
        start_stamp = clock
        info: dict[str, Any] = dict(
            cell=cell,
            session=session_id,
            trial=index,
            from_point=trial.from_point,
            to_point=trial.to_point,
            participant=trial.participant,
            source=trial.source,
        )
        start = TrialInfo(seq=trial_seq, stamp=start_stamp, frame_seq=seq, phase="start", **info)
        rec.write(trial_key, start, _ns(start_stamp))
        trial_seq += 1
        stamp = start_stamp
        for sample in trial.samples:
            stamp = start_stamp + (sample.t - t0)
            frame = frame_from_sample(
                sample, cell=cell, seq=seq, session=session_id, trial=index, stamp=stamp
            )
            rec.write(frame_key, frame, _ns(stamp))
            seq += 1
        end = TrialInfo(
            seq=trial_seq, stamp=stamp, frame_seq=seq - 1, phase="end", frames=len(trial.samples), **info
        )
        rec.write(trial_key, end, _ns(stamp))
        trial_seq += 1
        clock = stamp + FRAME_PERIOD_S
    rec.add_metadata("session", {"id": session_id, "cell": cell, **(metadata or {})})
    rec.close()
    return path


def _ns(stamp: float) -> int:
    return round(stamp * 1e9)


def load_session(path: Path | str) -> SessionFile:
    """Decode and validate every message of a session file: one cut short, a bad message, a stamp
    beyond ``MAX_ABS_STAMP_S`` or a frame's not after its trial's previous is a ``BadFile`` naming
    its position."""
    events: list[SessionEvent] = []
    last: dict[int, float] = {}  # per trial, its last frame's stamp
    for msg in read_messages(path, on_cut=refuse_truncated):
        parsed = parse_key(msg.topic)
        if parsed.suffix not in (keys.TRACKER_FRAME.suffix, keys.TRACKER_TRIAL.suffix):
            continue
        model = (
            keys.TRACKER_FRAME.model
            if parsed.suffix == keys.TRACKER_FRAME.suffix
            else keys.TRACKER_TRIAL.model
        )
        message = decode_recorded(path, msg, model)
        assert isinstance(message, TrackerFrame | TrialInfo)
        _check_stamp(path, msg, message, last)
        events.append(SessionEvent(message, msg.payload, msg.position))
    return SessionFile(Path(path), events, read_metadata(path))


def _check_stamp(
    path: Path | str, msg: RecordedMessage, message: TrackerFrame | TrialInfo, last: dict[int, float]
) -> None:
    """A stamp every reader can take: finite, within ``MAX_ABS_STAMP_S``, a frame's after its
    trial's previous frame's (a predictor's window, a velocity, a replay's clock need it)."""
    stamp = message.stamp
    if not math.isfinite(stamp) or abs(stamp) > MAX_ABS_STAMP_S:
        reason = f"stamp {stamp!r} s, beyond any tracker's clock (|stamp| <= {MAX_ABS_STAMP_S:g} s)"
        raise BadFile(path, msg.position, reason)
    if not isinstance(message, TrackerFrame):
        return
    previous = last.get(message.trial)
    if previous is not None and stamp <= previous:
        how = "the same as" if stamp == previous else "before"
        raise BadFile(
            path,
            msg.position,
            f"stamp {stamp!r} s, {how} trial {message.trial}'s previous frame ({previous!r} s): "
            "a trial's stamps must increase",
        )
    last[message.trial] = stamp


def bundled_sessions(pattern: str = "**/*.mcap") -> list[Path]:
    return sorted(SESSIONS_DIR.glob(pattern))


def trial_events(session: SessionFile, trial: int, settle_s: float = 0.0) -> list[SessionEvent]:
    """One trial's start, frames and end; its last frame is then held for ``settle_s`` more (the
    hand stays where the reach ended, at 34 Hz), so a robot still on its way can arrive within
    the trial."""
    start = end = None
    frames: list[TrackerFrame] = []
    for e in session.events:
        m = e.message
        if isinstance(m, TrialInfo) and m.trial == trial:
            start, end = (m, end) if m.phase == "start" else (start, m)
        elif isinstance(m, TrackerFrame) and m.trial == trial:
            frames.append(m)
    if start is None or end is None or not frames:
        raise _incomplete(session, trial, start, ended=end is not None)
    last = frames[-1]
    zero = (0.0, 0.0, 0.0) if last.hand_velocity is not None else None
    held = [
        last.model_copy(update={"stamp": last.stamp + k * FRAME_PERIOD_S, "hand_velocity": zero})
        for k in range(1, round(settle_s / FRAME_PERIOD_S) + 1)
    ]
    kept = [e for e in session.events if isinstance(e.message, TrackerFrame) and e.message.trial == trial]
    return [
        SessionEvent(start, encode(start)),
        *kept,
        *(SessionEvent(f, encode(f)) for f in held),
        SessionEvent(end, encode(end)),
    ]


def load_any_session(path: Path | str, cache_dir: Path) -> SessionFile:
    """A session from an MCAP file, or from a tracker CSV (``sessions import``'s format), which is
    converted once into ``cache_dir``; one without a trial is a ``BadFile``."""
    path = Path(path)
    session = _csv_session(path, cache_dir) if is_csv(path) else load_session(path)
    if not session.trials:
        raise BadFile(path, None, "no trial in it (no tracker/trial start): not a session")
    _check_trials(session)
    return session


def _check_trials(session: SessionFile) -> None:
    """Every trial announced has an end and a frame (what a replay of it needs): else a ``BadFile``
    naming its start."""
    starts: dict[int, TrialInfo] = {}
    ends: set[int] = set()
    framed: set[int] = set()
    for e in session.events:
        m = e.message
        if isinstance(m, TrackerFrame):
            framed.add(m.trial)
        elif m.phase == "start":
            starts.setdefault(m.trial, m)
        else:
            ends.add(m.trial)
    for trial, start in starts.items():
        if trial not in ends or trial not in framed:
            raise _incomplete(session, trial, start, ended=trial in ends)


def _incomplete(session: SessionFile, trial: int, start: TrialInfo | None, ended: bool) -> BadFile:
    """Why ``trial`` cannot be replayed, naming its start message (the trial, without one)."""
    if start is None:
        known = sorted({t.trial for t in session.trials})
        return BadFile(session.path, None, f"no complete trial {trial}: no start of it (trials {known})")
    where = next((e.position for e in session.events if e.message is start and e.position), f"trial {trial}")
    if not ended:
        return BadFile(session.path, where, f"trial {trial} starts here and has no end (tracker/trial end)")
    return BadFile(session.path, where, f"trial {trial} starts here and ends with no frame in it")


def _csv_session(path: Path, cache_dir: Path) -> SessionFile:
    from services.dataio.importer import no_samples, read_tracker_csv

    out = cache_dir / f"{plain_stem(path)}.mcap"
    if not out.exists() or out.stat().st_mtime < path.stat().st_mtime:
        trials, report = read_tracker_csv(path)
        if not trials:
            raise no_samples(report)
        partial = out.with_name(f".{out.name}.partial")  # a conversion cut short is never the cache
        try:
            write_session(partial, plain_stem(path), trials)
            partial.replace(out)
        finally:
            partial.unlink(missing_ok=True)
    return load_session(out)
