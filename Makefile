# Two commands do all the set-up on a fresh machine (Python >= 3.11 on PATH):
#   make demo   creates .venv, installs the project, flies the demo
#   make test   creates .venv, installs the project and its test tools, runs lint, types, tests
# Test tiers (budgets on a clean clone of two cores):
#   make test-fast   unit, contract, integration without the slow flights: the inner loop (~1 min)
#   make test        lint, types, and every test but the fault tier (<= 15 min)
#   make faults      tests/faults: the fault matrix on real processes, heavy fuzzing, and the
#                    long_flight demo variants (ArduCopter, secure) (<= 30 min)
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-test
DEMO_STAMP := $(VENV)/.installed-demo

.PHONY: demo test test-fast faults lint lint-docker typecheck unit bench certs compose-demo clean

$(VENV)/bin/python:
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip

# The demo needs the runtime and the plot only; the tests add MAVProxy, MAVSDK and the linters.
$(DEMO_STAMP): pyproject.toml | $(VENV)/bin/python
	$(PY) -m pip install --quiet -e '.[plot]'
	touch $(DEMO_STAMP)

$(STAMP): pyproject.toml | $(VENV)/bin/python
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP) $(DEMO_STAMP)

demo: $(DEMO_STAMP)
	$(PY) -m stack.demo

lint: $(STAMP) lint-docker
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .

# Debian's docker-compose validates the compose file (installed when missing: CI is root on Debian).
lint-docker: $(STAMP)
	command -v docker-compose > /dev/null || (apt-get update -qq && \
	    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends docker-compose > /dev/null)
	cd docker && docker-compose -f compose.yaml config -q
	$(VENV)/bin/hadolint docker/Dockerfile

typecheck: $(STAMP)
	$(PY) -m mypy

unit: $(STAMP)
	$(PY) -m pytest --ignore=tests/faults -m "not long_flight"

test-fast: $(STAMP)
	$(PY) -m pytest --ignore=tests/faults -m "not slow and not system" -q

faults: $(STAMP)
	$(PY) -m pytest tests/faults
	$(PY) -m pytest --ignore=tests/faults -m long_flight

test: lint typecheck unit

# The compose stack from a fresh machine to a landed mission (docker/compose-demo.sh).
compose-demo: $(DEMO_STAMP)
	PY=$(PY) bash docker/compose-demo.sh

certs: $(STAMP)
	$(PY) -m stack.certs configs/secure/certs

bench: $(STAMP)
	mkdir -p runs/bench
	$(PY) bench/control_tick.py > runs/bench/control_tick.jsonl
	$(PY) bench/core_tick.py > runs/bench/core_tick.jsonl
	$(PY) bench/sim_speed.py > runs/bench/sim_speed.jsonl
	$(PY) bench/tracking.py > runs/bench/tracking.jsonl
	$(PY) bench/error_budget.py > runs/bench/error_budget.jsonl
	$(PY) bench/latency.py > runs/bench/latency.jsonl
	$(PY) bench/scale.py > runs/bench/scale.jsonl
	$(PY) bench/pose_path.py > runs/bench/pose_path.jsonl
	$(PY) bench/fleet_figure8.py > runs/bench/fleet_figure8.jsonl
	$(PY) -m pip install --quiet -e '.[test,qp-bench]'
	$(PY) bench/qp_solvers.py > runs/bench/qp_solvers.jsonl
	$(PY) bench/constrained.py > runs/bench/constrained.jsonl
	$(PY) bench/failover.py > runs/bench/failover.jsonl
	$(PY) bench/render_performance.py runs/bench/control_tick.jsonl runs/bench/core_tick.jsonl runs/bench/sim_speed.jsonl \
	    runs/bench/tracking.jsonl runs/bench/error_budget.jsonl runs/bench/latency.jsonl runs/bench/scale.jsonl \
	    runs/bench/pose_path.jsonl runs/bench/fleet_figure8.jsonl runs/bench/qp_solvers.jsonl \
	    runs/bench/constrained.jsonl runs/bench/failover.jsonl > docs/performance.md
	$(PY) bench/faults.py --lockstep > runs/bench/faults.jsonl
	$(PY) bench/render_reliability.py runs/bench/faults.jsonl > docs/reliability.md

clean:
	rm -rf $(VENV) runs .pytest_cache .mypy_cache .ruff_cache
