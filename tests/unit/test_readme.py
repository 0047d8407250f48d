"""The README's figures are what their files say: every generated block renders from results/."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from services.stack import REPO
from services.tools.readme import BENCH, EVAL, RENDERERS, blocks, differing, render

pytestmark = pytest.mark.unit
README = REPO / "README.md"


def test_every_generated_block_agrees_with_its_files() -> None:
    stale = differing(README.read_text())
    assert stale == [], f"README blocks {stale} differ from their files: run `make readme`"


def test_every_renderer_has_its_block_once_and_its_files_exist() -> None:
    names = blocks(README.read_text())
    assert sorted(names) == sorted(RENDERERS), names
    for files, _ in RENDERERS.values():
        for name in files:
            assert (REPO / name).is_file(), f"{name} is missing: run make bench / make eval"


def test_every_bench_file_says_which_command_machine_and_commit_made_it() -> None:
    files = [*sorted((REPO / BENCH).glob("*.json")), REPO / EVAL / "run.json"]
    assert len(files) >= 12
    for path in files:
        prov = json.loads(path.read_text())["provenance"]
        assert prov["command"].startswith("hapticflow "), path
        assert prov["commit"] and prov["machine"]["cores"] and prov["machine"]["cpu"], path


def test_a_changed_figure_in_a_file_changes_the_readme(tmp_path: Path) -> None:
    """Break a number in a copy of gp.json: the README no longer agrees and the new value shows."""
    shutil.copytree(REPO / "results", tmp_path / "results")
    gp = tmp_path / BENCH / "gp.json"
    data = json.loads(gp.read_text())
    i = data["window_s"].index(2.0)
    data["models"]["egp"]["median_ms"][i] = 123.0
    gp.write_text(json.dumps(data))
    text = README.read_text()
    assert differing(text, tmp_path) == ["table1"]
    assert "**123** (" in render(text, tmp_path)


def test_an_unknown_block_is_refused() -> None:
    text = "<!-- generated: nosuch (from x) -->\nold\n<!-- end generated: nosuch -->\n"
    with pytest.raises(ValueError, match="nosuch"):
        render(text)


def test_text_outside_the_blocks_is_kept() -> None:
    text = README.read_text()
    first = text.index("<!-- generated: ")
    assert render(text)[:first] == text[:first]
