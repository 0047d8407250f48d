from __future__ import annotations

import os
from pathlib import Path

import pytest
from pydantic import ValidationError

from services.predictor.settings import PredictorSettings
from services.runtime.settings import SERVICE_CONFIG_DIR, parse_settings

pytestmark = pytest.mark.unit


@pytest.fixture(autouse=True)
def no_settings_from_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    """The shell running the tests may set HAPTICFLOW_* (a deploy's values): not here."""
    for name in [n for n in os.environ if n.startswith("HAPTICFLOW_")]:
        monkeypatch.delenv(name)


def test_settings_come_from_toml_env_and_flags(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    assert PredictorSettings.model_config.get("toml_file") == SERVICE_CONFIG_DIR / "predictor.toml"
    # the deploy file holds the defaults: a file of non-defaults shows the TOML is read at all
    toml = tmp_path / "predictor.toml"
    toml.write_text('model = "egp"\nwindow_s = 3.5\ncv_samples = 7\n')
    monkeypatch.setitem(PredictorSettings.model_config, "toml_file", toml)
    settings = parse_settings(PredictorSettings, [])
    assert (settings.model, settings.window_s, settings.cv_samples) == ("egp", 3.5, 7)
    monkeypatch.setenv("HAPTICFLOW_PREDICTOR_MODEL", "none")
    settings = parse_settings(PredictorSettings, [])
    assert (settings.model, settings.window_s) == ("none", 3.5)  # env over TOML, field by field
    settings = parse_settings(PredictorSettings, ["--model", "cv", "--window-s", "1.5", "--cell", "c2"])
    assert (settings.model, settings.window_s, settings.cell, settings.cv_samples) == ("cv", 1.5, "c2", 7)


def test_bad_settings_are_refused_with_the_value(monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(ValidationError) as flag:
        parse_settings(PredictorSettings, ["--window-s", "-1"])
    [error] = flag.value.errors()
    assert (error["loc"], error["input"]) == (("window_s",), "-1")
    assert "window_s" in str(flag.value) and "input_value='-1'" in str(flag.value)
    monkeypatch.setenv("HAPTICFLOW_PREDICTOR_MODEL", "gp9")
    with pytest.raises(ValidationError) as env:
        parse_settings(PredictorSettings, [])
    [error] = env.value.errors()
    assert (error["loc"], error["input"]) == (("model",), "gp9")
    assert "model" in str(env.value) and "input_value='gp9'" in str(env.value)
