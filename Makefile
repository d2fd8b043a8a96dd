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

# Two passes: everything else on two workers, then the wall-clock flights alone (they must
# not share the two cores with other work).  pytest's exit 5 ("no tests collected") fails.
test: $(STAMP)
	@$(BIN)/python -m pytest -q -n 2 -m "not realtime"; rc=$$?; \
	  if [ $$rc -eq 5 ]; then echo "make test: no tests were collected"; exit 1; fi; [ $$rc -eq 0 ] || exit $$rc
	@$(BIN)/python -m pytest -q -m realtime; rc=$$?; \
	  if [ $$rc -eq 5 ]; then echo "make test: no real-time tests were collected"; exit 1; fi; exit $$rc

lint: $(STAMP)
	$(BIN)/ruff check dynamics flightstack mavlink_bridge tests bench
	$(BIN)/mypy

bench: $(STAMP)
	$(BIN)/python bench/bench_simulator.py
	$(BIN)/python bench/bench_control.py
	$(BIN)/python bench/bench_mavlink.py
	$(BIN)/python bench/bench_campaign.py --quick

clean:
	rm -rf $(VENV) demo_out .pytest_cache
