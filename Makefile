# hapticflow: `make up` runs the pipeline, `make test` runs the tests. Both install into .venv first.
PY ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp
# PROFILE=secure: TLS router with user/password auth and access control, with this installation's
# own certificates (run/certs/, `make certs`) and passwords (run/secrets/, `make credentials`).
# Either way every listener is on loopback and the watch command is a client (it opens none).
PROFILE ?= default
SECRETS := run/secrets
ifeq ($(PROFILE),secure)
HF_ENDPOINT ?= tls/127.0.0.1:7448
SUPERVISOR_CONF := deploy/supervisor/hapticflow-secure.conf
UP_DEPS := certs credentials
PROFILE_TAG := $(empty) (secure profile: TLS, user/password, access control)
WATCH_CONFIG = --mode client --config $(SECRETS)/observer.json5 --connect $(HF_ENDPOINT)
VIEW_CONFIG = --zenoh $(SECRETS)/observer.json5 --connect $(HF_ENDPOINT)
else ifeq ($(PROFILE),default)
HF_ENDPOINT ?= tcp/127.0.0.1:7447
SUPERVISOR_CONF := deploy/supervisor/hapticflow.conf
UP_DEPS :=
PROFILE_TAG :=
WATCH_CONFIG = --mode client --config deploy/zenoh/client.json5 --connect $(HF_ENDPOINT)
VIEW_CONFIG = --connect $(HF_ENDPOINT)
else
$(error PROFILE must be default or secure, not '$(PROFILE)')
endif
HF_BRIDGE_ARGS ?= --pacing realtime --loop
# SPEED_PROFILE: how fast the prop may move where (deploy/speed_profiles/): paper (Table 3) or iso15066
SPEED_PROFILE ?= paper
HF_SPEED_PROFILE := $(SPEED_PROFILE)
export HF_ENDPOINT HF_BRIDGE_ARGS HF_SPEED_PROFILE

.PHONY: install lock library certs credentials up test test-unit eval eval-full bench bench-intent bench-intent-eval readme lint typecheck schemas sessions clean

install: $(STAMP)

# Every machine installs the same set: requirements.lock pins every package (build backend included)
# with its hashes, and nothing outside it is installed (--no-deps). `make lock` regenerates it. pip
# installs it: uv did so in 30 s instead of 83 s here, but the processes of the tests then ran about
# 20 % slower (tests/faults/test_supervised_kills.py 30 s → 36–39 s, the whole suite 14:23 → 16:02;
# cause not found), which cost more than it saved.
$(STAMP): pyproject.toml requirements.lock
	@$(PY) -c 'import sys; v = sys.version_info[:2]; sys.exit(None if v == (3, 11) else f"hapticflow needs Python 3.11 (requirements.lock is locked for it), found {v[0]}.{v[1]}: set PY=")'
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --require-hashes --no-deps -r requirements.lock
	$(BIN)/python -m pip install --quiet --no-deps --no-build-isolation -e .
	$(BIN)/python -m pip check
	touch $(STAMP)

UV_VERSION := 0.13.15
UV := run/uv/bin/uv
$(UV):
	$(PY) -m venv run/uv && run/uv/bin/python -m pip install --quiet uv==$(UV_VERSION)

# Resolves pyproject.toml (its [dev] extra and its build backend) into requirements.lock with uv,
# run from a throwaway venv so that uv itself is never a dependency of the project. The pins
# already in the lock are kept where pyproject.toml allows them; `make lock LOCK_ARGS=--upgrade`
# takes the newest versions it allows.
LOCK_ARGS ?=
lock: | $(UV)
	$(PY) -c 'import tomllib; print("\n".join(tomllib.load(open("pyproject.toml", "rb"))["build-system"]["requires"]))' \
	  | $(UV) pip compile pyproject.toml - --extra dev --generate-hashes --python-version 3.11 \
	      --python-platform x86_64-manylinux_2_28 --custom-compile-command 'make lock' --quiet $(LOCK_ARGS) -o requirements.lock

library: $(STAMP)
	$(BIN)/hapticflow library --speed-profile paper
	$(BIN)/hapticflow library --speed-profile iso15066

# CA + router TLS certificate in run/certs/ (idempotent; openssl required). HOST=name[,ip,...]
# adds the router's host names/addresses other hosts connect to (the TLS clients check them).
HOST ?=
certs:
	@deploy/secure/make-certs.sh run/certs $(HOST)

# This installation's passwords and Zenoh profiles in run/secrets/ (owner-only, ignored by git):
# keeps the passwords already there. CELLS=cell0,cell1: one identity per service per cell, each
# allowed its own cell only; CONNECT/LISTEN: the router endpoint clients use / the router binds.
CELLS ?=
CONNECT ?= $(if $(filter secure,$(PROFILE)),$(HF_ENDPOINT),tls/127.0.0.1:7448)
LISTEN ?= $(CONNECT)
credentials: $(STAMP)
	@$(BIN)/hapticflow secure credentials --out $(SECRETS) --cells '$(CELLS)' --connect $(CONNECT) --listen $(LISTEN)

up: library $(UP_DEPS)
	@mkdir -p run/logs run/recordings
	@echo "hapticflow$(PROFILE_TAG): router on $(HF_ENDPOINT); replaying sessions/ ($(HF_BRIDGE_ARGS)); speed profile $(SPEED_PROFILE). Ctrl-C stops."
	@echo "watch: $(BIN)/zenoh $(WATCH_CONFIG) subscribe -k 'hri/**' --decoder hapticflow"
	@echo "see it in 3D (Rerun): $(BIN)/hapticflow view $(VIEW_CONFIG)   (headless: --save run/view.rrd, then $(BIN)/rerun --bind 127.0.0.1 run/view.rrd; a browser: --web)"
	@echo "in Foxglove: open run/recordings/<newest>.mcap with deploy/foxglove/hapticflow.json as the layout"
	@$(BIN)/supervisord -c $(SUPERVISOR_CONF)

# the tests ride the paper's library (the iso15066 tests build the few segments they need); the
# pure unit tests run on every core (pytest-xdist); the rest, which start the processes and hold
# them to 34 Hz, two at a time: a 34 Hz pipeline takes ~0.4 of a core here, so two fit on two
# cores (measured: 356-409 s instead of 617-738 s, every test passing); the tests that share a
# machine-wide resource (this checkout's run/, Ray's default ports, the netns subnets, the secure
# stack of test_secure.py) share an xdist_group per resource and run one after the other
TEST_WORKERS ?= auto
PROCESS_TEST_WORKERS ?= 2
test: $(STAMP)
	$(BIN)/hapticflow library --speed-profile paper
	$(BIN)/python -m pytest tests/unit -n $(TEST_WORKERS)
	$(BIN)/python -m pytest --ignore=tests/unit -n $(PROCESS_TEST_WORKERS) --dist loadgroup --durations=15

# every run of both speed profiles in-process, and through the five processes every strategy and
# mode on the first session's first 4 trials (their metrics compared trial by trial); eval-full
# takes every run both ways
eval: library
	$(BIN)/hapticflow eval --processes sample --speed-profile paper,iso15066 --out results/eval --json results/eval/trials.json

eval-full: library
	$(BIN)/hapticflow eval --processes all --speed-profile paper,iso15066 --out results/eval --json results/eval/trials.json

# Every figure the README quotes: each command writes its JSON (with the command, the commit and
# the machine under "provenance") into results/bench/, then the README's tables are regenerated
# from those files. About 45 min here (bench view's picture needs a Vulkan driver: a GPU's or Mesa's lavapipe); run on an otherwise idle machine. The not-bundled reach
# recordings come from $(SHARED_DATA) (../shared/data beside the checkout).
SHARED_DATA ?= ../shared/data
BENCH := results/bench
REACH := run/reach
PREDICT_ARGS := --model cgp --model egp --model egp-converged --model cv --model none
bench: library
	@mkdir -p $(BENCH) $(REACH)
	$(BIN)/hapticflow library --json $(BENCH)/library.json
	$(BIN)/hapticflow timeline sessions/real/kinesis-cc25.mcap --trial 0 --strategy STA --strategy STB \
	  --json $(BENCH)/timeline-2-11.json
	$(BIN)/hapticflow eval --in-process --sweep alpha_on=distance,threshold --sweep r2_from=predicted,hand \
	  --strategies STC,STD,STF,STV --executor-mode complete --out run/eval-alpha --json $(BENCH)/alpha-readings.json
	$(BIN)/hapticflow intent-eval sessions/real/kinesis-cc25.mcap sessions/synthetic/*.mcap --json $(BENCH)/intent-bundled.json \
	  --figures $(BENCH)
	$(BIN)/hapticflow intent-eval sessions/real/kinesis-cc25.mcap --json $(BENCH)/intent-kinesis.json
	$(BIN)/hapticflow intent-eval sessions/synthetic/*.mcap --method belief --method gaze --json $(BENCH)/intent-gaze.json
	$(MAKE) bench-intent
	$(BIN)/hapticflow bench belief --json $(BENCH)/belief.json
	$(BIN)/hapticflow bench gp --json $(BENCH)/gp.json
	$(BIN)/hapticflow predict-eval sessions/real/kinesis-cc25.mcap sessions/synthetic/synthetic-p01.mcap \
	  $(PREDICT_ARGS) --json $(BENCH)/predict-bundled.json
	$(BIN)/hapticflow sessions check-reach $(SHARED_DATA)/reach/kinesis/rtgData_bad.txt --format kinesis \
	  --rate 85 --limit 0 --csv-out $(REACH)/rtgData_bad.csv
	$(BIN)/hapticflow predict-eval $(REACH)/rtgData_bad.csv $(PREDICT_ARGS) --json $(BENCH)/predict-kinesis-bad.json
	for t in Task1/Human1/trial1 Task1/Human2/trial1 Task3/Human2/trial2; do \
	  $(BIN)/hapticflow sessions check-reach $(SHARED_DATA)/reach/human_assembly/$$t.txt --format assembly \
	    --limit 0 --csv-out $(REACH)/assembly-$$(echo $$t | tr / -).csv || exit 1; done
	$(BIN)/hapticflow predict-eval $(REACH)/assembly-*.csv $(PREDICT_ARGS) --json $(BENCH)/predict-assembly.json
	$(BIN)/hapticflow bench cells --json $(BENCH)/cells.json
	$(BIN)/hapticflow bench cells --stamps regular --json $(BENCH)/cells-regular.json
	$(BIN)/hapticflow bench cells --goal-belief --json $(BENCH)/cells-belief.json
	$(BIN)/hapticflow bench replay --pacing acked --json $(BENCH)/replay-acked.json
	$(BIN)/hapticflow bench replay --pacing acked --inflight 4 --json $(BENCH)/replay-acked-inflight4.json
	$(BIN)/hapticflow bench replay --pacing realtime --json $(BENCH)/replay-realtime.json
	$(BIN)/hapticflow bench latency --seconds 600 --json $(BENCH)/latency-10min.json
	$(BIN)/hapticflow bench lsl --json $(BENCH)/lsl.json
	$(BIN)/hapticflow bench lsl --split --session sessions/synthetic/synthetic-p01.mcap --json $(BENCH)/lsl-split.json
	$(BIN)/hapticflow bench lsl --rate 90 --split --session sessions/synthetic/synthetic-p01.mcap --json $(BENCH)/lsl-90hz.json
	$(BIN)/hapticflow bench soak --minutes 10 --json $(BENCH)/soak-10min.json
	$(BIN)/hapticflow bench latency --seconds 60 --no-scene-3d --json $(BENCH)/latency-no-scene.json
	$(BIN)/hapticflow bench latency --seconds 60 --json $(BENCH)/latency-scene.json
	$(BIN)/hapticflow bench view --seconds 60 --screenshot $(BENCH)/view.png --at 33.4 --json $(BENCH)/view.json
	for b in local ray; do $(BIN)/hapticflow eval --sweep r=0.1,0.2,0.3 window=1.0,1.5,2.0,2.5 \
	  --strategies STD,STG --executor-mode complete --backend $$b --fresh --out run/sweep-$$b \
	  --json $(BENCH)/sweep-$$b.json || exit 1; done
	$(BIN)/hapticflow tune --param commit_p=0.5:0.95 --param release_p=0.05:0.45 --param hold_rest_p=0.2:0.8 \
	  --budget 27 --against-grid --fresh --out run/tune --json $(BENCH)/tune.json
	$(BIN)/hapticflow report readme

# The goal belief fitted on the shared real reaches (issue 26) and intent-eval on each of them:
# ~12 min. The fit's ranges are the ones the README's "Fitted on real reaches" quotes.
GAZE := $(SHARED_DATA)/gaze
FIT_SPACE := --param beta=0:80:1 --param rest_beta=0:100:1 --param switch_per_s=0.05:3:0.05 \
  --param gaze_weight=0.5:40:0.5 --param near_weight=0:10:0.1 --param near_spacing=0.05:1:0.05 \
  --param smoothing_s=0.02:0.3:0.01 --param rest_speed_m_s=0.03:0.3:0.01 --param rest_prior=0:0.95:0.05
bench-intent: $(STAMP)
	@mkdir -p $(BENCH)
	$(BIN)/hapticflow tune --objective intent $(FIT_SPACE) --budget 200 --data $(SHARED_DATA) \
	  --out run/tune-intent --json $(BENCH)/belief-fit.json
	$(MAKE) bench-intent-eval

# intent-eval on every shared reach with the defaults (set from belief-fit.json's "fitted" and
# "commitment.chosen", which tests/unit/test_belief_fit.py holds them to)
bench-intent-eval: $(STAMP)
	@mkdir -p $(BENCH) $(REACH)
	$(BIN)/hapticflow intent-eval $(GAZE)/K01_*.csv.gz --points $(GAZE)/points_K01.csv --json $(BENCH)/intent-kitchen.json
	$(BIN)/hapticflow intent-eval $(GAZE)/K01_*_fixed.csv.gz --points $(GAZE)/points_K01.csv \
	  --method gaze --json $(BENCH)/intent-kitchen-fixed.json
	$(BIN)/hapticflow intent-eval $(GAZE)/K01_*.csv.gz --points $(GAZE)/points_K01.csv --no-gaze \
	  --json $(BENCH)/intent-kitchen-hand.json
	$(BIN)/hapticflow sessions reach-targets $(SHARED_DATA)/reach/kinesis/rtgData.txt --format kinesis \
	  --csv-out $(REACH)/kinesis-targets.csv --points-out $(REACH)/kinesis-targets-points.csv
	$(BIN)/hapticflow intent-eval $(REACH)/kinesis-targets.csv --points $(REACH)/kinesis-targets-points.csv \
	  --json $(BENCH)/intent-kinesis-targets.json
	$(BIN)/hapticflow sessions reach-targets $(SHARED_DATA)/reach/human_assembly/Task*/Human*/trial*.txt \
	  --format assembly --csv-out $(REACH)/assembly-targets.csv --points-out $(REACH)/assembly-targets-points.csv
	$(BIN)/hapticflow intent-eval $(REACH)/assembly-targets.csv --points $(REACH)/assembly-targets-points.csv \
	  --json $(BENCH)/intent-assembly-targets.json

# The README's generated tables from results/ (`--check` fails where the README differs).
readme: $(STAMP)
	$(BIN)/hapticflow report readme

# the executor's unit tests read the trajectory library from its cache: build it first, visibly
test-unit: $(STAMP)
	$(BIN)/hapticflow library --speed-profile paper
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
