"""``hapticflow eval --sweep``: on a local Ray cluster (``ray start --head``, two workers) the runs
equal the local backend's exactly; a sweep whose driver is killed midway resumes from its store,
running only what is missing, and ends with the table an uninterrupted sweep has."""

from __future__ import annotations

import os
import re
import secrets
import signal
import subprocess
import sys
import time
from pathlib import Path

import polars as pl
import pytest
from polars.testing import assert_frame_equal

from services.dataio.sessions import SESSIONS_DIR
from services.stack import HAPTICFLOW, REPO
from tests.conftest import free_port, wait_until

# the Ray instances of this file and of tests/security/test_ray_listeners.py take Ray's default ports
# beside the ones given (its dashboard agent's, its client server's): one at a time under pytest-xdist
pytestmark = [pytest.mark.integration, pytest.mark.xdist_group("ray")]
SESSION = SESSIONS_DIR / "real" / "kinesis-cc25.mcap"
GRID = ["--sweep", "r=0.1,0.3", "--strategies", "STD,STG", "--executor-mode", "complete", "--no-figures"]
RAY = str(Path(sys.executable).with_name("ray"))
COUNTS = re.compile(r"(\d+) from the store, (\d+) run now, (\d+) failed")


def sweep(out: Path, *args: str, env: dict[str, str] | None = None) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [*HAPTICFLOW, "eval", str(SESSION), *GRID, "--out", str(out), *args],
        env=env,
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )


def finished(proc: subprocess.Popen[str], timeout: float = 300) -> tuple[int, int, int]:
    """(from the store, run now, failed) once it has ended well."""
    try:
        output, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)  # the sweep and its worker pool
        raise
    assert proc.returncode == 0, output[-3000:]
    counts = COUNTS.findall(output)
    assert counts, output[-3000:]
    stored, ran, failed = (int(c) for c in counts[-1])
    return stored, ran, failed


def runs(out: Path) -> pl.DataFrame:
    return pl.read_parquet(out / "sweep-runs.parquet")


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("local")
    assert finished(sweep(out, "--backend", "local")) == (0, 4, 0)  # 2 settings × 2 strategies
    return out


def test_a_sweep_on_a_local_ray_cluster_equals_the_local_backends(
    uninterrupted: Path, tmp_path: Path
) -> None:
    port = free_port()
    # Ray 2.61 authenticates every cluster by token: this run's own, for the cluster and the driver
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0", "RAY_AUTH_TOKEN": secrets.token_hex(32)}
    started = subprocess.run(
        [
            RAY,
            "start",
            "--head",
            f"--port={port}",
            "--num-cpus=2",
            "--include-dashboard=false",
            "--disable-usage-stats",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
    )
    assert started.returncode == 0, started.stdout + started.stderr
    try:
        out = tmp_path / "ray"
        assert finished(sweep(out, "--backend", "ray", "--address", f"127.0.0.1:{port}", env=env)) == (
            0,
            4,
            0,
        )
    finally:
        subprocess.run([RAY, "stop", "--force"], capture_output=True, timeout=120, env=env)
    local, ray = runs(uninterrupted), runs(out)
    assert len(local) == 4 * 7  # every trial of the session, per setting and strategy
    assert_frame_equal(local, ray)  # every run's metrics, exactly


def test_a_killed_sweep_resumes_with_only_the_missing_runs(uninterrupted: Path, tmp_path: Path) -> None:
    out = tmp_path / "resumed"
    store = out / "store"
    driver = sweep(out, "--backend", "local", "--workers", "1")  # one at a time: stopped between runs
    try:
        wait_until(lambda: len(list(store.glob("*.json"))) >= 1, 240, "a first run stored", interval=0.05)
    finally:
        os.killpg(driver.pid, signal.SIGKILL)  # the driver and its worker, mid-run
        driver.wait(30)
    time.sleep(0.5)
    kept = len(list(store.glob("*.json")))
    assert 1 <= kept < 4, kept
    stored, ran, failed = finished(sweep(out, "--backend", "local"))
    assert (stored, ran, failed) == (kept, 4 - kept, 0)
    assert_frame_equal(runs(uninterrupted), runs(out))
    assert (out / "sweep.csv").read_text() == (uninterrupted / "sweep.csv").read_text()
    assert finished(sweep(out, "--backend", "local")) == (4, 0, 0)  # nothing left to run
    assert finished(sweep(out, "--backend", "local", "--fresh")) == (0, 4, 0)


def test_a_failed_run_is_listed_and_the_sweep_goes_on(tmp_path: Path) -> None:
    from tests.unit.test_view import short_session

    session = short_session(tmp_path / "short.mcap")
    done = subprocess.run(
        [
            *HAPTICFLOW,
            "eval",
            str(session),
            "--sweep",
            "r=0.1,0",
            "--strategies",
            "STD",
            "--executor-mode",
            "complete",
            "--no-figures",
            "--out",
            str(tmp_path / "sweep"),
        ],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 1, done.stdout + done.stderr  # some runs failed: said by the exit code too
    assert "0 from the store, 2 run now, 1 failed" in done.stderr, done.stderr
    line = (
        "failed r=0 short STD complete: ValidationError: SelectorSettings.r: Input should be greater than 0"
        " (got '0')"
    )
    assert line in done.stderr.splitlines(), done.stderr
    table = (tmp_path / "sweep" / "sweep.md").read_text()
    assert "## Failed runs" in table and line.replace("failed ", "- ", 1) in table
    assert runs(tmp_path / "sweep")["setting"].unique().to_list() == ["r=0.1"]  # the rest went on
