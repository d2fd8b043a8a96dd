# Two entry points: `make demo` (the main job) and `make test` (the whole suite).
# Both create .venv from nothing when it is missing or older than pyproject.toml.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[dev]"
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/flightstack demo --out demo_out

test: $(STAMP)
	$(BIN)/python -m pytest -q -n 2; rc=$$?; if [ $$rc -eq 5 ]; then echo "no tests collected"; exit 1; fi; exit $$rc

lint: $(STAMP)
	$(BIN)/ruff check dynamics flightstack mavlink_bridge tests bench
	$(BIN)/mypy

bench: $(STAMP)
	$(BIN)/python bench/bench_simulator.py

clean:
	rm -rf $(VENV) demo_out .pytest_cache
