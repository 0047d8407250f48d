from __future__ import annotations

import pytest
from pydantic import ValidationError

from services.predictor.__main__ import PredictorSettings
from services.runtime.settings import parse_settings

pytestmark = pytest.mark.unit


def test_settings_come_from_toml_env_and_flags(monkeypatch: pytest.MonkeyPatch) -> None:
    assert parse_settings(PredictorSettings, []).model == "cgp"  # deploy/services/predictor.toml
    monkeypatch.setenv("HAPTICFLOW_PREDICTOR_MODEL", "none")
    assert parse_settings(PredictorSettings, []).model == "none"
    settings = parse_settings(PredictorSettings, ["--model", "cv", "--window-s", "1.5", "--cell", "c2"])
    assert (settings.model, settings.window_s, settings.cell) == ("cv", 1.5, "c2")


def test_bad_settings_are_refused_with_the_value(monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises((ValidationError, SystemExit)):
        parse_settings(PredictorSettings, ["--window-s", "-1"])
    monkeypatch.setenv("HAPTICFLOW_PREDICTOR_MODEL", "gp9")
    with pytest.raises(ValidationError, match="gp9"):
        parse_settings(PredictorSettings, [])
