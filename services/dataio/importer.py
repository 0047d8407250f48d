"""Importers: tracker CSV files and the real reach recordings, with a row-by-row report.

Nothing is dropped silently: every row that does not become a sample is listed in the
``ImportReport`` with its row number, column, value and reason.

CSV format (one trial per file, or a ``trial`` column to split): ``t,hand_x,hand_y,hand_z``
(s, m, robot base frame), optional ``hand_vx,hand_vy,hand_vz``,
``head_x,head_y,head_z,head_qx,head_qy,head_qz,head_qw``, ``gaze_x,gaze_y,gaze_z`` (unit), and
optional ``from_point,to_point`` (constant within a trial, ``0 <= id < 2**31``). Empty or NaN hand
cells are tracker dropouts; ``t`` need not be uniform but must increase (by ``MIN_STEP_S`` at
least), within ``|t| <= 1e9`` s, and the trials back to back may last at most as long.
"""

from __future__ import annotations

import csv
import math
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from schemas.timing import FRAME_PERIOD_S
from services.dataio.errors import BadFile, csv_header, csv_rows, text_file
from services.dataio.samples import MAX_ABS_STAMP_S, TrackerSample, TrialRecord

HAND = ("hand_x", "hand_y", "hand_z")
VEL = ("hand_vx", "hand_vy", "hand_vz")
HEAD = ("head_x", "head_y", "head_z")
HEAD_Q = ("head_qx", "head_qy", "head_qz", "head_qw")
GAZE = ("gaze_x", "gaze_y", "gaze_z")
UNIT_TOLERANCE = 0.05
# Samples of a trial closer than this are refused: no tracker samples at 1 MHz, and a step of it
# stays a step once the trial is moved onto a session's clock (|stamp| <= MAX_ABS_STAMP_S, whose
# float spacing is 1.2e-7 s): a session made of the file has stamps that increase
MIN_STEP_S = 1e-6
# A point id is a scene's index of its points (the cockpit has 18): 2**31 is beyond any scene and
# within every integer a session's ids travel as (msgpack, JSON, Parquet's int32, numpy)
POINT_ID_LIMIT = 2**31


@dataclass(frozen=True)
class RowProblem:
    row: int  # 1-based line number in the file (the header is line 1)
    column: str
    value: str
    reason: str
    action: str  # what the importer did: "dropped row", "ignored field", "normalised"

    def __str__(self) -> str:
        return f"line {self.row}: {self.column}={self.value!r}: {self.reason} -> {self.action}"


@dataclass
class ImportReport:
    source: str
    rows: int = 0
    accepted: int = 0
    problems: list[RowProblem] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def add(self, row: int, column: str, value: object, reason: str, action: str) -> None:
        self.problems.append(RowProblem(row, column, str(value), reason, action))

    @property
    def by_reason(self) -> Counter[str]:
        return Counter(p.reason for p in self.problems)

    @property
    def dropped(self) -> int:
        return sum(1 for p in self.problems if p.action == "dropped row")

    def summary(self) -> str:
        reasons = ", ".join(f"{r}: {n}" for r, n in self.by_reason.most_common()) or "none"
        return (
            f"{self.source}: {self.rows} data rows, {self.accepted} samples accepted, "
            f"{self.dropped} rows dropped; problems by reason: {reasons}"
        )

    def to_text(self, limit: int | None = None) -> str:
        lines = [self.summary(), *[f"note: {n}" for n in self.notes]]
        shown = self.problems if limit is None else self.problems[:limit]
        lines += [str(p) for p in shown]
        if limit is not None and len(self.problems) > limit:
            lines.append(f"... {len(self.problems) - limit} more problems")
        return "\n".join(lines)

    def check_accounting(self) -> None:
        """Every data row is either a sample or a dropped-row problem."""
        if self.accepted + self.dropped != self.rows:
            raise AssertionError(f"{self.source}: {self.accepted} + {self.dropped} != {self.rows} rows")


def no_samples(report: ImportReport) -> BadFile:
    """A file none of whose rows became a sample, with the first reason."""
    if not report.rows:
        return BadFile(report.source, None, "no samples: no data rows")
    first = f" (the first: {report.problems[0]})" if report.problems else ""
    return BadFile(report.source, None, f"no samples: all {report.rows} data rows dropped{first}")


def _number(text: str | None) -> float | None:
    """A finite float, None for an empty/NaN cell; ValueError for anything else."""
    if text is None:
        return None
    text = text.strip()
    if text == "" or text.lower() in ("nan", "na", "null"):
        return None
    value = float(text)
    if not math.isfinite(value):
        raise ValueError("infinite")
    return value


def _group(
    row: dict[str, str], names: Sequence[str], line: int, report: ImportReport
) -> tuple[float, ...] | None:
    """An optional group of columns: all present and finite, else None (reported if partial/bad)."""
    if not all(n in row for n in names):
        return None
    values: list[float] = []
    for n in names:
        try:
            v = _number(row[n])
        except ValueError:
            report.add(line, n, row[n], "not a number", "ignored field")
            return None
        if v is None:
            if any((row[m] or "").strip() for m in names):
                report.add(line, n, row[n], "missing in a partly filled group", "ignored field")
            return None
        values.append(v)
    return tuple(values)


def read_tracker_csv(path: Path | str) -> tuple[list[TrialRecord], ImportReport]:
    path = Path(path)
    report = ImportReport(str(path))
    trials: dict[str, TrialRecord] = {}
    last_t: dict[str, float] = {}
    clock = 0.0  # the session time the samples so far take, trials back to back
    with text_file(path, newline="") as f:
        reader = csv.DictReader(f)
        header = csv_header(path, reader)
        missing = [c for c in ("t", *HAND) if c not in header]
        if missing:
            raise BadFile(path, "line 1", f"missing required columns {missing}; header is {header}")
        known = {"t", "trial", "from_point", "to_point", *HAND, *VEL, *HEAD, *HEAD_Q, *GAZE}
        extra = [c for c in header if c not in known]
        if extra:
            report.notes.append(f"columns ignored: {extra}")
        for line, row in enumerate(csv_rows(path, reader), start=2):
            report.rows += 1
            trial_id = (row.get("trial") or "0").strip() or "0"
            try:
                t = _number(row["t"])
            except ValueError:
                report.add(line, "t", row["t"], "not a number", "dropped row")
                continue
            if t is None:
                report.add(line, "t", row["t"], "no time", "dropped row")
                continue
            if abs(t) > MAX_ABS_STAMP_S:
                reason = f"beyond any tracker's clock (|t| <= {MAX_ABS_STAMP_S:g} s)"
                report.add(line, "t", row["t"], reason, "dropped row")
                continue
            try:
                hand = [_number(row[c]) for c in HAND]
            except ValueError:
                bad = next(c for c in HAND if not _is_number_or_empty(row[c]))
                report.add(line, bad, row[bad], "not a number", "dropped row")
                continue
            if any(v is None for v in hand):
                col = next(c for c, v in zip(HAND, hand, strict=True) if v is None)
                report.add(line, col, row[col], "tracker dropout (empty or NaN)", "dropped row")
                continue
            if trial_id in last_t and t <= last_t[trial_id]:
                reason = "duplicate time" if t == last_t[trial_id] else "time goes backwards"
                report.add(line, "t", row["t"], f"{reason} (previous {last_t[trial_id]})", "dropped row")
                continue
            if trial_id in last_t and t - last_t[trial_id] < MIN_STEP_S:
                reason = f"time step under {MIN_STEP_S:g} s (previous {last_t[trial_id]})"
                report.add(line, "t", row["t"], reason, "dropped row")
                continue
            # the session it becomes has its trials back to back (sessions.write_session)
            grown = t - last_t[trial_id] if trial_id in last_t else (FRAME_PERIOD_S if last_t else 0.0)
            if clock + grown > MAX_ABS_STAMP_S:
                reason = f"the trials back to back last over {MAX_ABS_STAMP_S:g} s, a session's clock"
                report.add(line, "t", row["t"], reason, "dropped row")
                continue
            clock += grown
            last_t[trial_id] = t
            gaze = _unit(_group(row, GAZE, line, report), "gaze", line, report)
            quat = _unit(_group(row, HEAD_Q, line, report), "head_q", line, report)
            record = trials.get(trial_id)
            if record is None:
                record = trials[trial_id] = TrialRecord(
                    [],
                    _point(row, "from_point", line, report),
                    _point(row, "to_point", line, report),
                    source=f"CSV import of {path.name}",
                )
            record.samples.append(
                TrackerSample(
                    t=t,
                    hand=(hand[0], hand[1], hand[2]),  # type: ignore[arg-type]
                    hand_velocity=_group(row, VEL, line, report),  # type: ignore[arg-type]
                    head_position=_group(row, HEAD, line, report),  # type: ignore[arg-type]
                    head_orientation=quat,  # type: ignore[arg-type]
                    gaze_direction=gaze,  # type: ignore[arg-type]
                )
            )
            report.accepted += 1
    report.check_accounting()
    return [trials[k] for k in trials if trials[k].samples], report


def _unit(
    values: tuple[float, ...] | None, name: str, line: int, report: ImportReport
) -> tuple[float, ...] | None:
    """A direction or quaternion scaled to unit length; a zero one is ignored (both reported)."""
    if values is None:
        return None
    norm = math.sqrt(sum(v * v for v in values))
    if norm == 0:
        report.add(line, name, values, f"zero {name}", "ignored field")
        return None
    if abs(norm - 1) > UNIT_TOLERANCE:
        report.add(line, name, f"|{name}|={norm:.3f}", f"{name} not of unit length", "normalised")
    return tuple(v / norm for v in values)


def _is_number_or_empty(text: str | None) -> bool:
    try:
        _number(text)
    except ValueError:
        return False
    return True


def _point(row: dict[str, str], name: str, line: int, report: ImportReport) -> int | None:
    """A trial's point id (``from_point``, ``to_point``), None if empty, not a whole number or out
    of ``0 <= id < POINT_ID_LIMIT`` (reported)."""
    text = row.get(name)
    if not text:
        return None
    try:
        value = float(text)
    except ValueError:  # "abc"
        report.add(line, name, text, "not a point id", "ignored field")
        return None
    if not value.is_integer():  # "nan", "inf", "2.5"
        report.add(line, name, text, "not a point id", "ignored field")
        return None
    if not 0 <= value < POINT_ID_LIMIT:  # "1e30", "-1"
        report.add(line, name, text, f"not a point id (0 <= id < {POINT_ID_LIMIT})", "ignored field")
        return None
    return int(value)


# -- real reach recordings -------------------------------------------------------------------

KINESIS_RATE_HZ = 85.0
KINESIS_JUMP_M = 0.05  # one frame at 85 Hz: 50 mm is 4 m/s, beyond a human finger
ASSEMBLY_JUMP_M = 0.2


@dataclass
class ReachTrial:
    trial: int
    t: np.ndarray  # s
    xyz: np.ndarray  # m, the recording's own frame
    lines: np.ndarray  # source line per sample


def read_kinesis(path: Path | str, rate_hz: float | None = None) -> tuple[list[ReachTrial], ImportReport]:
    """The kinesis reach-to-grasp format (tab-separated, mm): the index fingertip per trial.

    Time is frameN / 85 Hz (the time column has glitches). Files without ``frameN`` have no time
    base and are refused unless ``rate_hz`` is given (then rows are taken as consecutive frames).
    Occluded fingers, non-numeric cells, repeated or backward frame numbers and one-frame jumps
    over 5 cm are reported and dropped.
    """
    path = Path(path)
    report = ImportReport(str(path))
    with text_file(path) as f:
        header = f.readline().rstrip("\n").split("\t")
        rows = [line.rstrip("\n").split("\t") for line in f]
    col = {name: i for i, name in enumerate(header)}
    needed = ["trialN", "indexXraw", "indexYraw", "indexZraw"]
    missing = [c for c in needed if c not in col]
    if missing:
        raise BadFile(path, "line 1", f"missing columns {missing}; header is {header}")
    standard = ["subjName", "IOD", "trialN", "time", "globalTime", "frameN", "indexXraw"]
    if header[: len(standard)] != standard:
        report.notes.append(f"columns in a non-standard order: {header} (read by name)")
    has_frames = "frameN" in col
    if not has_frames:
        if rate_hz is None:
            raise BadFile(
                path,
                "line 1",
                f"no frameN column, so no time base (columns: {header}); pass a rate to take rows as "
                "consecutive frames",
            )
        report.notes.append(f"no frameN column: rows taken as consecutive frames at {rate_hz} Hz")
    rate = rate_hz or KINESIS_RATE_HZ
    occluded = col.get("fingersOccluded")
    per_trial: dict[int, list[tuple[float, float, float, float, int]]] = {}
    last_frame_seen: dict[int, float] = {}
    row_in_trial: Counter[int] = Counter()
    for line, cells in enumerate(rows, start=2):
        report.rows += 1
        if len(cells) != len(header):
            report.add(line, "<row>", f"{len(cells)} cells", f"expected {len(header)} cells", "dropped row")
            continue
        try:
            trial = int(float(cells[col["trialN"]]))
        except (ValueError, OverflowError):  # OverflowError: "inf"
            report.add(line, "trialN", cells[col["trialN"]], "not a number", "dropped row")
            continue
        row_in_trial[trial] += 1
        try:
            frame = float(cells[col["frameN"]]) if has_frames else float(row_in_trial[trial])
        except ValueError:
            report.add(line, "frameN", cells[col["frameN"]], "not a number", "dropped row")
            continue
        seen_before = last_frame_seen.get(trial)
        last_frame_seen[trial] = max(frame, seen_before or frame)
        if seen_before is not None and frame - seen_before > 1:
            report.add(
                line,
                "frameN",
                f"{frame - seen_before - 1:g} frame(s) missing before it",
                "missing frames",
                "kept row (gap left in time)",
            )
        try:
            xyz = [_number(cells[col[c]]) for c in needed[1:]]
        except ValueError:
            bad = next(c for c in needed[1:] if not _is_number_or_empty(cells[col[c]]))
            report.add(line, bad, cells[col[bad]], "not a number", "dropped row")
            continue
        if any(v is None for v in xyz):
            c = next(c for c, v in zip(needed[1:], xyz, strict=True) if v is None)
            report.add(line, c, cells[col[c]], "tracker dropout (empty or NaN)", "dropped row")
            continue
        if occluded is not None and cells[occluded].strip() not in ("0", "0.0"):
            report.add(line, "fingersOccluded", cells[occluded], "marker occluded", "dropped row")
            continue
        samples = per_trial.setdefault(trial, [])
        if samples and frame <= samples[-1][0]:
            reason = "repeated frame" if frame == samples[-1][0] else "frame number goes backwards"
            report.add(
                line, "frameN", cells[col["frameN"]], f"{reason} (after {samples[-1][0]:g})", "dropped row"
            )
            continue
        p = (xyz[0] / 1000.0, xyz[1] / 1000.0, xyz[2] / 1000.0)  # type: ignore[operator]
        if samples:
            gap = frame - samples[-1][0]
            jump = math.dist(p, samples[-1][1:4])
            if jump > KINESIS_JUMP_M * gap and len(samples) == 1:
                # A trial's first row left over from the previous trial: the outlier is that row.
                stale = samples.pop()
                report.add(
                    int(stale[4]),
                    "index",
                    f"{jump * 1000:.1f} mm from the next row",
                    "isolated first sample (stale from the previous trial)",
                    "dropped row",
                )
                report.accepted -= 1
            elif jump > KINESIS_JUMP_M * gap:
                report.add(
                    line,
                    "index",
                    f"{jump * 1000:.1f} mm in {gap:g} frame(s)",
                    "position jump (tracking error)",
                    "dropped row",
                )
                continue
        samples.append((frame, *p, line))
        report.accepted += 1
    report.check_accounting()
    if not per_trial:
        raise no_samples(report)
    trials = []
    for trial, samples in sorted(per_trial.items()):
        arr = np.array(samples)
        trials.append(ReachTrial(trial, (arr[:, 0] - arr[0, 0]) / rate, arr[:, 1:4], arr[:, 4].astype(int)))
    return trials, report


def read_assembly(path: Path | str, rate_hz: float = 30.0, joint: int = 1) -> tuple[ReachTrial, ImportReport]:
    """Human_Assembly_Data: T × 18 (six joints × xyz, m); ``joint`` 1 is the right wrist.

    The sampling rate is undocumented (30 Hz assumed, the D415's rate). NaNs and one-frame
    jumps over 0.2 m (pose-tracking errors) are reported and dropped.
    """
    path = Path(path)
    report = ImportReport(str(path))
    report.notes.append(
        f"sampling rate undocumented: {rate_hz} Hz assumed; joint {joint} (0 left wrist, 1 right)"
    )
    keep: list[tuple[float, float, float, float, int]] = []
    names = ["x", "y", "z"]
    with text_file(path) as f:
        for line, text in enumerate(f, start=1):
            report.rows += 1
            cells = text.split()
            if len(cells) != 18:
                report.add(line, "<row>", f"{len(cells)} cells", "expected 18 cells", "dropped row")
                continue
            try:
                xyz = [_number(c) for c in cells[3 * joint : 3 * joint + 3]]
            except ValueError:
                report.add(line, "<row>", text[:40], "not a number", "dropped row")
                continue
            if any(v is None for v in xyz):
                c = next(names[i] for i, v in enumerate(xyz) if v is None)
                report.add(line, f"joint{joint}.{c}", "nan", "tracker dropout (NaN)", "dropped row")
                continue
            frame = float(line - 1)
            p = (float(xyz[0]), float(xyz[1]), float(xyz[2]))  # type: ignore[arg-type]
            if keep:
                gap = frame - keep[-1][0]
                jump = math.dist(p, keep[-1][1:4])
                if jump > ASSEMBLY_JUMP_M:
                    report.add(
                        line,
                        f"joint{joint}",
                        f"{jump:.3f} m in {gap:g} frame(s)",
                        "position jump (pose-tracking error)",
                        "dropped row",
                    )
                    continue
            keep.append((frame, *p, line))
            report.accepted += 1
    report.check_accounting()
    if not keep:
        raise no_samples(report)
    arr = np.array(keep)
    return ReachTrial(0, arr[:, 0] / rate_hz, arr[:, 1:4], arr[:, 4].astype(int)), report


def write_reach_csv(trials: Sequence[ReachTrial], out: Path | str) -> Path:
    """Accepted reach samples in the tracker CSV format (``t,hand_x,hand_y,hand_z,trial``)."""
    out = Path(out)
    with open(out, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["t", *HAND, "trial"])
        for trial in trials:
            for t, p in zip(trial.t, trial.xyz, strict=True):
                writer.writerow([f"{t:.6f}", f"{p[0]:.6f}", f"{p[1]:.6f}", f"{p[2]:.6f}", trial.trial])
    return out


def write_report(reports: Iterable[ImportReport], out: Path | str) -> Path:
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n\n".join(r.to_text() for r in reports) + "\n")
    return out
