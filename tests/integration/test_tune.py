"""``hapticflow tune`` through its command: its runs are the sweep's (its best setting's score is
the mean ``eval --sweep`` gives that setting, read from the tune's store), a second start runs
nothing, and a setting the selector refuses is listed, not fatal."""

from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path

import polars as pl
import pytest

from services.stack import HAPTICFLOW, REPO
from tests.integration.test_sweep import SESSION

pytestmark = pytest.mark.integration
SPACE = ["--param", "commit_p=0.5:0.95", "--param", "release_p=0.05:0.45"]
MADE_NOW = re.compile(r"; (\d+) runs made now")


def tune(out: Path, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*HAPTICFLOW, "tune", str(SESSION), "--budget", "4", "--workers", "2", "--out", str(out), *args],
        cwd=REPO, capture_output=True, text=True, timeout=300,
    )  # fmt: skip


def test_a_tune_starts_again_from_its_store_and_eval_sweep_reads_its_runs_there(tmp_path: Path) -> None:
    out = tmp_path / "tune"
    done = tune(out, *SPACE, "--against-grid", "--json", str(out / "tune.json"))
    assert done.returncode == 0, done.stderr[-3000:]
    settings = pl.read_csv(out / "tune-settings.csv")
    assert settings["source"].to_list() == ["defaults"] + ["tune"] * 4 + ["grid"] * 4
    assert settings.filter(pl.col("source") == "grid")["setting"].to_list() == [
        "commit_p=0.50 release_p=0.05", "commit_p=0.50 release_p=0.45",
        "commit_p=0.95 release_p=0.05", "commit_p=0.95 release_p=0.45",
    ]  # fmt: skip
    assert MADE_NOW.findall(done.stdout) == ["9"]  # the defaults and 8 settings, × 1 session
    figures = json.loads((out / "tune.json").read_text())
    best = figures["best"]["tune"]
    assert figures["best_so_far"]["tune"][-1] == pytest.approx(best["value"], abs=1e-12)
    # the same setting through eval --sweep, from the tune's store: the same mean Tr
    sweep = subprocess.run(
        [*HAPTICFLOW, "eval", str(SESSION), "--sweep", *(f"{k}={v}" for k, v in best["setting"].items()),
         "--strategies", "STG", "--executor-mode", "complete", "--no-figures",
         "--out", str(tmp_path / "sweep"), "--store", str(out / "store")],
        cwd=REPO, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert sweep.returncode == 0, sweep.stderr[-3000:]
    assert "1 from the store, 0 run now" in sweep.stdout + sweep.stderr
    trs = pl.read_parquet(tmp_path / "sweep" / "sweep-runs.parquet")["Tr"]
    assert best["missed"] == trs.null_count() == 0
    assert best["value"] == pytest.approx(trs.mean(), abs=1e-12)
    again = tune(out, *SPACE, "--against-grid")
    assert again.returncode == 0, again.stderr[-3000:]
    assert MADE_NOW.findall(again.stdout) == ["0"]
    assert pl.read_csv(out / "tune-settings.csv").equals(settings)


def test_a_refused_setting_is_listed_and_the_search_goes_on(tmp_path: Path) -> None:
    # release_p above commit_p: the selector refuses it (release_p at most commit_p)
    done = tune(tmp_path / "tune", "--param", "commit_p=0.3:0.6", "--param", "release_p=0.3:0.6")
    assert done.returncode == 1, done.stderr[-3000:]
    settings = pl.read_csv(tmp_path / "tune" / "tune-settings.csv")
    refused = settings.filter(pl.col("score").is_null())
    scored = settings.filter(pl.col("score").is_not_null())
    assert len(refused) + len(scored) == 5 and len(refused) > 0 and len(scored) > 1, settings
    for row in refused.iter_rows(named=True):
        assert float(row["set_release_p"]) > float(row["set_commit_p"]), row
        assert "release_p" in row["error"] and row["setting"] in done.stdout, row
    assert "## Failed settings" in done.stdout
