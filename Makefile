# hapticflow: `make up` runs the pipeline, `make test` runs the tests. Both install into .venv first.
PY ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp
# PROFILE=secure: TLS router with user/password auth and access control (deploy/secure/).
PROFILE ?= default
ifeq ($(PROFILE),secure)
HF_ENDPOINT ?= tls/127.0.0.1:7448
SUPERVISOR_CONF := deploy/supervisor/hapticflow-secure.conf
UP_DEPS := certs
PROFILE_TAG := $(empty) (secure profile: TLS, user/password, access control)
WATCH_CONFIG = --mode client --config deploy/secure/observer.json5 --connect $(HF_ENDPOINT)
else ifeq ($(PROFILE),default)
HF_ENDPOINT ?= tcp/127.0.0.1:7447
SUPERVISOR_CONF := deploy/supervisor/hapticflow.conf
UP_DEPS :=
PROFILE_TAG :=
WATCH_CONFIG := --connect $(HF_ENDPOINT)
else
$(error PROFILE must be default or secure, not '$(PROFILE)')
endif
HF_BRIDGE_ARGS ?= --pacing realtime --loop
export HF_ENDPOINT HF_BRIDGE_ARGS

.PHONY: install library certs up test test-unit eval lint typecheck schemas sessions clean

install: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

library: $(STAMP)
	$(BIN)/hapticflow library

# Dev CA + router TLS certificate in run/certs/ (idempotent; openssl required).
certs:
	@deploy/secure/make-certs.sh run/certs

up: library $(UP_DEPS)
	@mkdir -p run/logs run/recordings
	@echo "hapticflow$(PROFILE_TAG): router on $(HF_ENDPOINT); replaying sessions/ ($(HF_BRIDGE_ARGS)). Ctrl-C stops."
	@echo "watch: $(BIN)/zenoh $(WATCH_CONFIG) subscribe -k 'hri/**' --decoder hapticflow"
	@$(BIN)/supervisord -c $(SUPERVISOR_CONF)

test: library
	$(BIN)/python -m pytest

eval: library
	$(BIN)/hapticflow eval --out results/eval --json results/eval/trials.json

test-unit: $(STAMP)
	$(BIN)/python -m pytest -m unit

lint: $(STAMP)
	$(BIN)/ruff check schemas services tests

typecheck: $(STAMP)
	$(BIN)/mypy schemas services tests

schemas: $(STAMP)
	$(BIN)/hapticflow schemas export schemas/jsonschema

sessions: $(STAMP)
	$(BIN)/hapticflow sessions generate

clean:
	rm -rf run .pytest_cache .mypy_cache .ruff_cache
