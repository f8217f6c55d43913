# Two commands do all the set-up on a fresh machine (Python >= 3.11 on PATH):
#   make demo   creates .venv, installs the project, flies the demo
#   make test   creates .venv, installs the project and its test tools, runs lint, types, tests
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test lint typecheck unit bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(PY) -m stack.demo

lint: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .

typecheck: $(STAMP)
	$(PY) -m mypy

unit: $(STAMP)
	$(PY) -m pytest

test: lint typecheck unit

bench: $(STAMP)
	mkdir -p runs/bench
	$(PY) bench/control_tick.py > runs/bench/control_tick.jsonl
	$(PY) bench/sim_speed.py > runs/bench/sim_speed.jsonl
	$(PY) bench/tracking.py > runs/bench/tracking.jsonl
	$(PY) bench/latency.py > runs/bench/latency.jsonl
	$(PY) bench/scale.py > runs/bench/scale.jsonl
	$(PY) bench/render_performance.py runs/bench/*.jsonl > docs/performance.md

clean:
	rm -rf $(VENV) runs .pytest_cache .mypy_cache .ruff_cache
