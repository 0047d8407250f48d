"""Hostile files given to the commands that read files: each says in one line on stderr what is wrong
(``hapticflow: <file>: <position>: <reason>``) and exits 1, no traceback; ``export`` of a recording
cut short writes the messages before the cut and says where it is."""

from __future__ import annotations

import gzip
import json
import random
import subprocess
import sys
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import msgpack
import polars as pl
import pytest
from mcap.writer import CompressionType, Writer
from typer.testing import CliRunner, Result

from schemas import keys
from schemas.codec import decode, to_json
from services.cli import app
from services.dataio.mcap_files import RecordedMessage, read_messages
from services.dataio.sessions import SESSIONS_DIR, load_session

pytestmark = pytest.mark.unit

REAL = SESSIONS_DIR / "real" / "kinesis-cc25.mcap"
BAD_INDEX = 5  # the message made bad: a frame (message 0 is the first trial's start)
CSV_HEADER = "t,hand_x,hand_y,hand_z\n"


def run(*args: str | Path) -> Result:
    return CliRunner().invoke(app, [str(a) for a in args])


def refused(result: Result, path: Path, *reasons: str) -> str:
    """The command's last line on stderr, once checked: exit 1, the file named, every reason in it."""
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert result.exit_code == 1 and isinstance(result.exception, SystemExit), (
        result.exception,
        result.output,
    )
    assert "Traceback" not in result.output and lines, result.output
    last = lines[-1]
    assert last.startswith(f"hapticflow: {path}: "), last
    assert all(r in last for r in reasons), (reasons, last)
    return last


# -- hostile MCAP files ----------------------------------------------------------------------


def junk(path: Path) -> Path:
    path.write_bytes(random.Random(24).randbytes(2000))
    return path


def empty(path: Path) -> Path:
    path.write_bytes(b"")
    return path


def cut(path: Path) -> Path:
    """The real session cut in the middle, as a writer killed or a copy broken off leaves it."""
    data = REAL.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    return path


def not_gzip(path: Path) -> Path:
    path = path.with_suffix(".mcap.gz")
    path.write_bytes(b"not gzip, not MCAP")
    return path


def folder(path: Path) -> Path:
    path.mkdir()
    return path


def missing(path: Path) -> Path:
    return path


def rewritten(
    path: Path, encoding: str, data: Callable[[int, RecordedMessage], bytes | None] = lambda i, m: None
) -> Path:
    """The real session rewritten on ``encoding`` channels, message ``i`` as ``data(i, m)`` (None: as
    it was; a message of ``b""`` is left out)."""
    with open(path, "wb") as f:
        writer = Writer(f, compression=CompressionType.ZSTD)
        writer.start(profile="", library="test")
        channels: dict[str, int] = {}
        for index, m in enumerate(read_messages(REAL)):
            if m.topic not in channels:
                schema = writer.register_schema(m.schema_name, "jsonschema", b"{}")
                channels[m.topic] = writer.register_channel(m.topic, encoding, schema)
            payload = data(index, m)
            if payload is None:
                payload = as_json(m.payload, m.topic) if encoding == "json" else m.payload
            if payload:
                writer.add_message(channels[m.topic], m.log_time_ns, payload, m.publish_time_ns)
        writer.finish()
    return path


def bad_message(path: Path, encoding: str) -> Path:
    """The real session rewritten on ``encoding`` channels, its message ``BAD_INDEX`` not decoding."""
    garbage = b"{not json" if encoding == "json" else b"\xc1 garbage"
    return rewritten(path, encoding, lambda i, m: garbage if i == BAD_INDEX else None)


def edited(index: int, **fields: object) -> Callable[[Path], Path]:
    """The real session on JSON channels, its message ``index`` with ``fields`` changed (given the
    message's own fields, a callable's value is its result)."""

    def make(path: Path) -> Path:
        def data(i: int, m: RecordedMessage) -> bytes | None:
            if i != index:
                return None
            own = msgpack.unpackb(m.payload)
            return json.dumps(
                {**own, **{k: v(own) if callable(v) else v for k, v in fields.items()}}
            ).encode()

        return rewritten(path, "json", data)

    return make


def as_json(payload: bytes, topic: str) -> bytes:
    model = keys.parse_key(topic).model
    assert model is not None
    return to_json(decode(payload, model))


def garbage_msgpack(path: Path) -> Path:
    return bad_message(path, "msgpack")


def garbage_json(path: Path) -> Path:
    return bad_message(path, "json")


def bad_log_time() -> int:
    return next(m.log_time_ns for i, m in enumerate(read_messages(REAL)) if i == BAD_INDEX)


MCAP_CASES: dict[str, tuple[Callable[[Path], Path], tuple[str, ...]]] = {
    "junk": (junk, ("byte 0: not an MCAP file",)),
    "empty": (empty, ("byte 0: an empty file",)),
    "cut": (cut, ("cut short", "past the file's end", "messages read before it")),
    "not-gzip": (not_gzip, ("byte 0: not an MCAP file",)),
    "folder": (folder, ("is a directory",)),
    "missing": (missing, ("no such file or directory",)),
    "garbage-msgpack": (garbage_msgpack, (f"message {BAD_INDEX} on hri/cell0/tracker/frame", "undecodable")),
    "garbage-json": (
        garbage_json,
        (f"message {BAD_INDEX} on hri/cell0/tracker/frame", "undecodable: not JSON"),
    ),
    # valid JSON and a valid frame, but no msgpack (the wire) can carry the integer: it was a traceback
    "huge-int-json": (
        edited(BAD_INDEX, seq=10**30),
        (f"message {BAD_INDEX} on hri/cell0/tracker/frame", "too_large: field seq: an integer of 100 bits"),
    ),
}


def evaluate(f: Path, out: Path) -> list[str | Path]:
    """``eval`` at its cheapest: one strategy and mode, in-process, no figures."""
    cheap = ["--in-process", "--no-figures", "--processes", "none", "--strategies", "STA"]
    return ["eval", f, *cheap, "--executor-mode", "complete", "--out", out]


MCAP_COMMANDS: dict[str, Callable[[Path, Path], list[str | Path]]] = {
    "inspect": lambda f, out: ["sessions", "inspect", f],
    "export": lambda f, out: ["export", f, "--parquet", out],
    "predict-eval": lambda f, out: ["predict-eval", f, "--model", "cv"],
    "intent-eval": lambda f, out: ["intent-eval", f, "--method", "sta"],
    "eval": evaluate,
    "convert": lambda f, out: ["sessions", "convert", f, "--out", out],
}


@pytest.mark.parametrize("command", MCAP_COMMANDS)
@pytest.mark.parametrize("case", MCAP_CASES)
def test_a_hostile_mcap_file_is_one_line_naming_it_and_exit_1(
    tmp_path: Path, case: str, command: str
) -> None:
    make, reasons = MCAP_CASES[case]
    path = make(tmp_path / f"{case}.mcap")
    result = run(*MCAP_COMMANDS[command](path, tmp_path / "out"))
    last = refused(result, path, *reasons)
    if f"message {BAD_INDEX} " in last:
        assert f"log time {bad_log_time()} ns" in last
    if command == "export" and case != "cut":
        assert not (tmp_path / "out").exists()  # nothing written
    if command == "convert":
        assert not (tmp_path / "out" / path.name).exists()  # no half conversion left behind


def test_export_of_a_recording_cut_short_writes_every_streams_messages_before_the_cut(tmp_path: Path) -> None:
    path = cut(tmp_path / "cut.mcap")
    result = run("export", path, "--parquet", tmp_path / "tables")
    read = Counter(keys.parse_key(m.topic).suffix for m in read_messages(path))  # the same bytes
    whole = Counter(keys.parse_key(m.topic).suffix for m in read_messages(REAL))
    last = refused(
        result, path, f"{sum(read.values())} messages read before it", "what came before it is written"
    )
    assert set(read) == {"tracker/frame", "tracker/trial"} and all(read[s] < whole[s] for s in whole), last
    written = {p.name: pl.read_parquet(p).height for p in (tmp_path / "tables").glob("*.parquet")}
    assert written == {f"{s.replace('/', '_')}.parquet": n for s, n in read.items()}
    assert "tracker/frame: " in result.stdout  # the files written are listed as for a whole file


def test_a_rosbag2_export_of_a_recording_cut_short_holds_every_message_before_the_cut(tmp_path: Path) -> None:
    from rosbags.rosbag2 import Reader

    path = cut(tmp_path / "cut.mcap")
    result = run("export", path, "--rosbag2", tmp_path / "bag")
    read = Counter(keys.parse_key(m.topic).suffix for m in read_messages(path))
    refused(result, path, f"{sum(read.values())} messages read before it", "what came before it is written")
    with Reader(tmp_path / "bag") as bag:  # rosbags' reader of the bag and its metadata.yaml
        frames = sum(c.msgcount for c in bag.connections if c.topic.endswith("/tracker/frame"))
    assert frames == read["tracker/frame"] > 0, result.stdout
    assert "rosbag2 (mcap" in result.stdout


def test_inspect_of_a_recording_cut_short_counts_the_messages_before_the_cut(tmp_path: Path) -> None:
    path = cut(tmp_path / "cut.mcap")
    result = run("sessions", "inspect", path)
    refused(result, path, "cut short")
    counts = Counter(m.topic for m in read_messages(path))
    assert f'"hri/cell0/tracker/frame": {counts["hri/cell0/tracker/frame"]}' in result.stdout


def test_the_installed_command_prints_the_line_and_no_traceback(tmp_path: Path) -> None:
    path = junk(tmp_path / "junk.mcap")
    command = Path(sys.executable).parent / "hapticflow"
    done = subprocess.run(
        [command, "export", path, "--parquet", tmp_path / "out"], capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 1 and "Traceback" not in done.stderr, done.stderr
    assert done.stderr.strip().splitlines()[-1].startswith(f"hapticflow: {path}: byte 0: not an MCAP file")


# -- well-formed MCAP files a session reader cannot take ------------------------------------


def stamp(index: int) -> float:
    """The stamp of the real session's message ``index``."""
    return next(
        float(msgpack.unpackb(m.payload)["stamp"]) for i, m in enumerate(read_messages(REAL)) if i == index
    )


def without(trial: int, what: Callable[[str, dict[str, object]], bool]) -> Callable[[Path], Path]:
    """The real session on JSON channels without ``trial``'s messages ``what`` picks (its topic, fields)."""

    def make(path: Path) -> Path:
        def data(i: int, m: RecordedMessage) -> bytes | None:
            fields = msgpack.unpackb(m.payload)
            return b"" if fields["trial"] == trial and what(m.topic, fields) else None

        return rewritten(path, "json", data)

    return make


FRAME = f"message {BAD_INDEX} on hri/cell0/tracker/frame"
# every message decodes, but a predictor's window, a velocity or a replay's clock cannot take the
# stamps: they were InputError and IndexError tracebacks (intent-eval, predict-eval, eval)
SESSION_CASES: dict[str, tuple[Callable[[Path], Path], tuple[str, ...]]] = {
    "stamp-repeated": (
        edited(BAD_INDEX, stamp=lambda own: stamp(BAD_INDEX - 1)),
        (FRAME, "the same as trial 0's previous frame", "a trial's stamps must increase"),
    ),
    "stamp-backwards": (
        edited(BAD_INDEX, stamp=lambda own: stamp(BAD_INDEX - 1) - 0.5),
        (FRAME, "before trial 0's previous frame", "a trial's stamps must increase"),
    ),
    "stamp-1e300": (edited(BAD_INDEX, stamp=1e300), (FRAME, "stamp 1e+300 s, beyond any tracker's clock")),
    "stamp-negative-1e300": (edited(BAD_INDEX, stamp=-1e300), (FRAME, "stamp -1e+300 s")),
    "trial-start-1e300": (edited(0, stamp=1e300), ("message 0 on hri/cell0/tracker/trial", "stamp 1e+300 s")),
}
SESSION_COMMANDS = {name: MCAP_COMMANDS[name] for name in ("predict-eval", "intent-eval", "eval")}


@pytest.mark.parametrize("command", SESSION_COMMANDS)
@pytest.mark.parametrize("case", SESSION_CASES)
def test_a_session_whose_stamps_do_not_increase_or_are_beyond_any_clock_is_one_line(
    tmp_path: Path, case: str, command: str
) -> None:
    make, reasons = SESSION_CASES[case]
    path = make(tmp_path / f"{case}.mcap")
    refused(run(*SESSION_COMMANDS[command](path, tmp_path / "out")), path, *reasons)


def trial_message(phase: str) -> Callable[[str, dict[str, object]], bool]:
    return lambda topic, fields: topic.endswith("tracker/trial") and fields["phase"] == phase


def frames(topic: str, fields: dict[str, object]) -> bool:
    return topic.endswith("tracker/frame")


def trial_start_index(trial: int) -> int:
    return next(
        i
        for i, m in enumerate(read_messages(REAL))
        if m.topic.endswith("tracker/trial") and msgpack.unpackb(m.payload)["trial"] == trial
    )


@pytest.mark.parametrize(
    ("case", "make", "reason"),
    [
        ("no-frames", without(1, frames), "trial 1 starts here and ends with no frame in it"),
        ("no-end", without(1, trial_message("end")), "trial 1 starts here and has no end"),
    ],
)
def test_eval_of_a_session_with_a_trial_it_cannot_replay_is_one_line_naming_its_start(
    tmp_path: Path, case: str, make: Callable[[Path], Path], reason: str
) -> None:
    """It was a ValueError traceback, once the processes had started."""
    path = make(tmp_path / f"{case}.mcap")
    last = refused(run(*evaluate(path, tmp_path / "out")), path, reason)
    assert f"message {trial_start_index(1)} on hri/cell0/tracker/trial" in last, last


# -- hostile CSV files -----------------------------------------------------------------------


CSV_CASES: dict[str, tuple[bytes, tuple[str, ...]]] = {
    "junk-lines": (
        (CSV_HEADER + "x,y,z,w\n\x01\x02\n0.1,a,b,c\n").encode(),
        ("no samples: all 3 data rows dropped", "line 2: t='x': not a number"),
    ),
    "nan": ((CSV_HEADER + "0,nan,0,0\n0.1,NaN,0,0\n").encode(), ("no samples", "tracker dropout")),
    "wrong-columns": (b"a,b,c\n1,2,3\n", ("line 1: missing required columns",)),
    "binary": (b"\xff\xfe\x00\x01 binary\n", ("line 1: not UTF-8 text",)),
    "gzip": (gzip.compress((CSV_HEADER + "0,0.1,0.2,0.3\n").encode()), ("not UTF-8 text", "a gzip file")),
    "huge-field": ((CSV_HEADER + "0,0.1,0.2," + "9" * 200_000 + "\n").encode(), ("line 2: not CSV",)),
    "empty": (b"", ("line 1: missing required columns",)),
    # an IndexError from the predictor, an OverflowError writing the session
    "times-1e300": (
        (CSV_HEADER + "1e300,0.1,0.2,0.3\n2e300,0.1,0.2,0.3\n").encode(),
        ("no samples: all 2 data rows dropped", "line 2: t='1e300': beyond any tracker's clock"),
    ),
}
CSV_COMMANDS: dict[str, Callable[[Path, Path], list[str | Path]]] = {
    "import": lambda f, out: ["sessions", "import", f, "--out", out / "session.mcap"],
    **{name: MCAP_COMMANDS[name] for name in ("predict-eval", "intent-eval", "eval")},
}


@pytest.mark.parametrize("command", CSV_COMMANDS)
@pytest.mark.parametrize("case", CSV_CASES)
def test_a_hostile_tracker_csv_is_one_line_naming_it_and_exit_1(
    tmp_path: Path, case: str, command: str
) -> None:
    content, reasons = CSV_CASES[case]
    path = tmp_path / f"{case}.csv"
    path.write_bytes(content)
    refused(run(*CSV_COMMANDS[command](path, tmp_path / "out")), path, *reasons)
    assert not (tmp_path / "out" / "session.mcap").exists()


def test_a_junk_point_id_in_a_csv_is_reported_and_ignored_like_any_junk_cell(tmp_path: Path) -> None:
    """Row by row, as the importer does with every junk cell (it was a traceback)."""
    path = tmp_path / "reach.csv"
    path.write_text(
        "t,hand_x,hand_y,hand_z,from_point,to_point\n0,0.1,0.2,0.3,abc,inf\n0.1,0.1,0.2,0.3,1,2\n"
    )
    result = run("sessions", "import", path, "--out", tmp_path / "s.mcap")
    assert result.exit_code == 0, result.output
    assert "line 2: from_point='abc': not a point id -> ignored field" in result.stdout
    assert "line 2: to_point='inf': not a point id -> ignored field" in result.stdout


@pytest.mark.parametrize("value", ["1e30", "-1", "2147483648", "2.5"])
def test_a_point_id_out_of_bounds_in_a_csv_is_reported_and_ignored(tmp_path: Path, value: str) -> None:
    """It was written as it came: 1e30 an integer of 100 bits, in a session no reader could take."""
    path, out = tmp_path / "reach.csv", tmp_path / "s.mcap"
    header = "t,hand_x,hand_y,hand_z,from_point,to_point\n"
    path.write_text(f"{header}0,0.1,0.2,0.3,{value},2147483647.0\n0.1,0.1,0.2,0.3,1,2\n")
    result = run("sessions", "import", path, "--out", out)
    assert result.exit_code == 0, result.output
    assert f"line 2: from_point={value!r}: not a point id" in result.stdout, result.stdout
    assert "to_point=" not in result.stdout  # the largest id is one
    trial = load_session(out).trials[0]
    assert (trial.from_point, trial.to_point) == (None, 2**31 - 1)


def test_csv_rows_a_sessions_clock_cannot_take_are_reported_and_dropped_and_the_rest_is_read(
    tmp_path: Path,
) -> None:
    """A t of 1e300 was a traceback from every reader; a step under a microsecond, or trials that
    last over 1e9 s back to back, became a session whose stamps do not increase or go beyond it."""
    reach = [f"{0.3 + 0.005 * k},0.1,0.2" for k in range(40)]
    rows = [f"{k / 34},{p},0" for k, p in enumerate(reach)]
    rows.append("1e300,0.5,0.1,0.2,0")  # line 42
    rows += [f"{5 + k / 34},{p},1" for k, p in enumerate(reach)]
    rows.append(f"{5 + 39 / 34 + 1e-9},0.5,0.1,0.2,1")  # line 83
    rows += [f"{-9e8 + k / 34},{p},2" for k, p in enumerate(reach)]
    rows.append("9e8,0.5,0.1,0.2,2")  # line 124
    path, out = tmp_path / "reach.csv", tmp_path / "s.mcap"
    path.write_text("t,hand_x,hand_y,hand_z,trial\n" + "\n".join(rows) + "\n")
    result = run("sessions", "import", path, "--out", out)
    assert result.exit_code == 0, result.output
    for line, t, reason in (
        (42, "1e300", "beyond any tracker's clock (|t| <= 1e+09 s)"),
        (83, rows[81].split(",")[0], "time step under 1e-06 s"),
        (124, "9e8", "the trials back to back last over 1e+09 s"),
    ):
        assert f"line {line}: t={t!r}: {reason}" in result.stdout, (line, result.stdout)
    assert "120 samples accepted, 3 rows dropped" in result.stdout
    assert len(load_session(out).frames) == 120  # its stamps increase, within the clock
    for command in ("predict-eval", "intent-eval", "eval"):
        done = run(*CSV_COMMANDS[command](path, tmp_path / command))
        assert done.exit_code == 0, (command, done.output)


def check_reach(f: Path) -> list[str | Path]:
    return ["sessions", "check-reach", f]


def points_for(f: Path) -> list[str | Path]:
    return ["intent-eval", REAL, "--points", f, "--method", "sta"]


KINESIS_HEADER = b"trialN\tframeN\tindexXraw\tindexYraw\tindexZraw\n"
OTHER_CASES: dict[str, tuple[bytes, Callable[[Path], list[str | Path]], tuple[str, ...]]] = {
    "reach-wrong-columns": (b"subjName\tIOD\n1\t2\n", check_reach, ("line 1: missing columns",)),
    "reach-no-time-base": (b"trialN\tindexXraw\tindexYraw\tindexZraw\n", check_reach, ("no frameN column",)),
    "reach-every-row-dropped": (
        KINESIS_HEADER + b"x\t1\t2\t3\t4\n1\t1\tnan\t1\t1\n",
        check_reach,
        ("no samples",),
    ),
    "reach-binary": (b"\x89PNG\r\n\x1a\n\x00\x00", check_reach, ("line 1: not UTF-8 text",)),
    "assembly-every-row-dropped": (
        " ".join(["nan"] * 18).encode() + b"\n1 2 3\n",
        lambda f: [*check_reach(f), "--format", "assembly"],
        ("no samples: all 2 data rows",),
    ),
    "points-wrong-columns": (b"id,x,y\n1,0,0\n", points_for, ("line 1: missing columns",)),
    "points-not-an-id": (b"id,x,y,z\n1,0,0,0\nseven,0,0,0\n", points_for, ("line 3: not an integer id",)),
    "points-nan": (b"id,x,y,z\n1,0,nan,0\n", points_for, ("line 2: a coordinate that is not finite",)),
    "points-none": (b"id,x,y,z\n", points_for, ("no points",)),
}


@pytest.mark.parametrize("case", OTHER_CASES)
def test_a_hostile_reach_recording_or_points_file_is_one_line(tmp_path: Path, case: str) -> None:
    content, command, reasons = OTHER_CASES[case]
    path = tmp_path / f"{case}.txt"
    path.write_bytes(content)
    refused(run(*command(path)), path, *reasons)


def test_the_error_crosses_processes_whole() -> None:
    """A sweep's worker hands it back pickled (an exception made again from its message would not be)."""
    import pickle

    from services.dataio.errors import BadFile, Truncated

    for error in (
        BadFile("a.mcap", "byte 0", "not an MCAP file"),
        Truncated("b.mcap", 46215, "cut short", 998),
    ):
        again = pickle.loads(pickle.dumps(error))
        assert type(again) is type(error) and str(again) == str(error) and again.position == error.position


# -- an evaluation's JSON files (report eval, report compare-trials) ----------------------------

RECORD = {
    "session": "s", "trial": 0, "strategy": "STA", "executor_mode": "complete", "from_point": 2,
    "to_point": 11, "Td": 1.0, "Tr": 2.0, "Dr": 0.5, "SPd": 1, "SPr": 1, "Dh": 0.9,
}  # fmt: skip
RUN = {"modes": ["complete"], "notes": ["an evaluation"]}


def trials_json(*records: object) -> bytes:
    return json.dumps({"trials": list(records)}).encode()


TRIALS_CASES: dict[str, tuple[bytes, tuple[str, ...]]] = {
    "binary": (b"\xff\xfe junk", ("line 1: not UTF-8 text",)),
    "not-json": (b'{"trials": [', ("line 1, column 13: not JSON",)),
    "too-deep": (b"[" * 100_000, ("not JSON this reader takes: RecursionError",)),
    "no-trials": (b'{"runs": 3}', ('not an evaluation\'s trials: an object with no "trials" array',)),
    "not-a-record": (trials_json(RECORD, 3), ("trials[1]: a number, not a trial record",)),
    "missing-field": (trials_json({"session": "s"}), ("trials[0]: no field trial, strategy",)),
    "wrong-type": (trials_json({**RECORD, "Td": "fast"}), ("trials[0]: field Td = 'fast': a string",)),
    "key-a-list": (trials_json({**RECORD, "trial": [0]}), ("trials[0]: field trial",)),
}


@pytest.mark.parametrize("case", TRIALS_CASES)
def test_hostile_trials_for_a_report_are_one_line(tmp_path: Path, case: str) -> None:
    """They were tracebacks (UnicodeDecodeError, JSONDecodeError, KeyError, TypeError)."""
    content, reasons = TRIALS_CASES[case]
    good, bad = tmp_path / "good.json", tmp_path / "trials.json"
    good.write_bytes(trials_json(RECORD))
    bad.write_bytes(content)
    refused(run("report", "compare-trials", good, bad), bad, *reasons)
    (tmp_path / "run.json").write_text(json.dumps(RUN))
    refused(run("report", "eval", "--out", tmp_path), bad, *reasons)
    assert not (tmp_path / "report.md").exists()


@pytest.mark.parametrize(
    ("content", "reason"),
    [
        (b"\xff junk", "line 1: not UTF-8 text"),
        (b"[]", "an array, not an evaluation's run"),
        (json.dumps({**RUN, "modes": ["../../elsewhere"]}).encode(), "field modes: "),
        (
            json.dumps({"modes": ["complete"], "sessions": ["s"], "strategies": ["STA"]}).encode(),
            "field runs",
        ),
    ],
)
def test_a_hostile_run_for_a_report_is_one_line(tmp_path: Path, content: bytes, reason: str) -> None:
    (tmp_path / "trials.json").write_bytes(trials_json(RECORD))
    (tmp_path / "run.json").write_bytes(content)
    refused(run("report", "eval", "--out", tmp_path), tmp_path / "run.json", reason)
    assert not (tmp_path / "report.md").exists()


def test_the_reports_of_good_files_are_as_before(tmp_path: Path) -> None:
    (tmp_path / "trials.json").write_bytes(trials_json(RECORD, {**RECORD, "from_point": None, "Td": None}))
    (tmp_path / "run.json").write_text(json.dumps(RUN))
    done = run("report", "eval", "--out", tmp_path)
    assert done.exit_code == 0 and "Table 7" in (tmp_path / "report.md").read_text(), done.output
    done = run("report", "compare-trials", tmp_path / "trials.json", tmp_path / "trials.json")
    assert done.exit_code == 0 and "0 differ" in done.stdout, done.output
