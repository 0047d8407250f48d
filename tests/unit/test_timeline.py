"""``hapticflow timeline`` on the bundled real 2→11 reach: the paper's STA detection order."""

from __future__ import annotations

import pytest

from services.dataio.sessions import SESSIONS_DIR
from services.evaluation.timeline import table, timeline

pytestmark = pytest.mark.unit


def test_sta_detects_the_papers_points_in_order_and_stb_detects_them_no_later() -> None:
    result = timeline(SESSIONS_DIR / "real" / "kinesis-cc25.mcap", 0, ["STA", "STB"])
    assert (result["from_point"], result["to_point"]) == (2, 11)
    sta, stb = result["strategies"]["STA"], result["strategies"]["STB"]
    assert [c["point"] for c in sta] == [2, 12, 6, 8, 9, 10, 11]  # paper §VI-A.2, fig. 16
    first_stb = {c["point"]: c["t_s"] for c in reversed(stb)}
    for c in sta[1:]:
        assert first_stb[c["point"]] <= c["t_s"], c
    assert "STA: 2 at 0.00 s, 12 at" in table(result)
