# hapticflow: `make up` runs the pipeline, `make test` runs the tests. Both install into .venv first.
PY ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp
HF_ENDPOINT ?= tcp/127.0.0.1:7447
HF_BRIDGE_ARGS ?= --pacing realtime --loop
export HF_ENDPOINT HF_BRIDGE_ARGS

.PHONY: install library up test test-unit eval lint typecheck schemas sessions clean

install: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

library: $(STAMP)
	$(BIN)/hapticflow library

up: library
	@mkdir -p run/logs run/recordings
	@echo "hapticflow: router on $(HF_ENDPOINT); replaying sessions/ ($(HF_BRIDGE_ARGS)). Ctrl-C stops."
	@echo "watch: $(BIN)/zenoh --connect $(HF_ENDPOINT) subscribe -k 'hri/**' --decoder hapticflow"
	@$(BIN)/supervisord -c deploy/supervisor/hapticflow.conf

test: library
	$(BIN)/python -m pytest

eval: library
	$(BIN)/hapticflow eval --out results/eval --json results/eval/trials.json

test-unit: $(STAMP)
	$(BIN)/python -m pytest -m unit

lint: $(STAMP)
	$(BIN)/ruff check schemas services tests

typecheck: $(STAMP)
	$(BIN)/mypy schemas services

schemas: $(STAMP)
	$(BIN)/hapticflow schemas export schemas/jsonschema

sessions: $(STAMP)
	$(BIN)/hapticflow sessions generate

clean:
	rm -rf run .pytest_cache .mypy_cache .ruff_cache
