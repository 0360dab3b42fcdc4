# Two commands do everything on a fresh machine: `make demo` and `make test`.
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
SCENARIO ?= deploy/scenarios/scenario1.toml
DEPLOY ?= deploy/sim.toml
DEMO_MAX_S ?= 900
SECURE_S ?= 60
SECURE_DIR := deploy/multihost/credentials

.PHONY: demo secure-demo test faults bench experiments trials install clean-venv

$(STAMP): pyproject.toml
	@command -v $(PY) >/dev/null 2>&1 || { echo "installing $(PY) (Debian)"; apt-get update -qq && apt-get install -y -qq python3.11 python3.11-venv; }
	@$(PY) -c "import venv, ensurepip" 2>/dev/null || { echo "installing python3.11-venv (Debian)"; apt-get install -y -qq python3.11-venv; }
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e ".[dev,plots]"
	touch $(STAMP)

install: $(STAMP)

# scenario 1 end to end: every service its own process; stops when the humanoid is at the goal
demo: $(STAMP)
	$(BIN)/tandem launch $(DEPLOY) --scenario $(SCENARIO) --duration $(DEMO_MAX_S) --summary

# the secured deployment on loopback (docs/deploy.md): the credentials if missing (git-ignored), the router,
# every service a client of it over mutual TLS with user/password and the access-control list, the mission
# loop, for SECURE_S seconds; then the router is stopped by its process id
secure-demo: $(STAMP)
	$(BIN)/python -m tandem certs --out $(SECURE_DIR)
	@$(BIN)/python -m tandem router deploy/multihost/router.json5 & router=$$!; \
	trap 'kill $$router 2>/dev/null; wait $$router 2>/dev/null' EXIT; \
	$(BIN)/python -m tandem launch deploy/multihost/sim.toml --duration $(SECURE_S) --summary || exit $$?; \
	kill -INT $$router; wait $$router

# the pure tests (unit, contract, firmware) on every core at once (pytest-xdist); then, one at a time, the
# tests that launch whole deployments and measure latencies, restarts and gaps (a busy host would move them).
# Both parts always run; the exit status is the first failure's.
PARALLEL_TESTS ?= tests/unit tests/contract tests/firmware
SERIAL_TESTS ?= tests/faults tests/integration
test: $(STAMP)
	@status=0; \
	$(BIN)/python -m pytest -q -n auto $(PARALLEL_TESTS) || status=$$?; \
	$(BIN)/python -m pytest -q $(SERIAL_TESTS) || { s=$$?; [ $$status -ne 0 ] || status=$$s; }; \
	exit $$status

# the whole fault suite with its long soak (tests marked soak; `make test` runs the rest), and the table of
# what it measured: docs/results/faults.md (the README's fault table)
FAULT_TESTS ?= tests/faults tests/integration/test_skeleton.py tests/integration/test_planner_service.py \
  tests/integration/test_secure.py tests/unit/test_hostile_inputs.py
faults: $(STAMP)
	TANDEM_FAULT_REPORT=docs/results/faults.md $(BIN)/python -m pytest -q -m "soak or not soak" $(FAULT_TESTS)

# the success rates over seeds: both thesis scenarios on the realistic world, TRIALS_SEEDS seeded missions each
# (seeds 11-30: 1-10 and 31 on are the tuning seeds), every one the whole deployment on the simulation clock as fast as
# it goes (docs/clock.md), TRIALS_JOBS at once (one per core at most); the failed trials' recordings in
# TRIALS_OUT/<scenario>/, the tables, JSON and figures copied to docs/results/trials/. A stopped run goes on
# from its finished trials: make trials TRIALS_OUT=<its folder> (tandem trials --resume, docs/trials.md)
TRIALS_SEEDS ?= 20
TRIALS_JOBS ?= 1
TRIALS_OUT ?= recordings/trials/$(shell date +%Y%m%d-%H%M%S)
trials: $(STAMP)
	for s in scenario1 scenario2; do \
	  out=$(TRIALS_OUT)/$$s; resume=$$([ -f $$out/trials.json ] && echo --resume); \
	  $(BIN)/tandem trials $$s --seeds $(TRIALS_SEEDS) --seed-start 11 --profile realistic --record failures \
	    --jobs $(TRIALS_JOBS) --out $$out $$resume || exit 1; \
	  mkdir -p docs/results/trials/$$s && cp $$out/trials.md $$out/trials.json $$out/*.png docs/results/trials/$$s/; \
	done

bench: $(STAMP)
	@for b in bench/bench_*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

# the thesis's experiments on both worlds, on a seed not used for tuning (tuning: seeds 1-2), written to
# docs/results (figures and tables in the README); then the plans
REPORT_SEED ?= 11
CONSISTENCY_SEEDS ?= 11 12 13 14 15
experiments: $(STAMP)
	for p in ideal realistic; do \
	  $(BIN)/tandem experiment localization --profile $$p --seed $(REPORT_SEED) --out docs/results/$$p/localization || exit 1; \
	  $(BIN)/tandem experiment humanoid --profile $$p --seed $(REPORT_SEED) --out docs/results/$$p/humanoid || exit 1; \
	done
	$(BIN)/tandem experiment consistency --profile realistic --seeds $(CONSISTENCY_SEEDS) --jobs 2 \
	  --out docs/results/realistic/consistency
	$(BIN)/tandem experiment table --out docs/results/summary.md
	$(BIN)/tandem plan deploy/scenarios/scenario1.toml --plot docs/results/plan-scenario1.png
	$(BIN)/tandem plan deploy/scenarios/scenario2.toml --plot docs/results/plan-scenario2.png

clean-venv:
	rm -rf $(VENV)
