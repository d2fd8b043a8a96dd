# Two entry points: `make demo` (the main job) and `make test` (the whole suite).
# Both create .venv from nothing when it is missing or older than pyproject.toml.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test docs lint bench pi-check clean clean-cache

# Numba compiles the kernels once per machine into their caches (~40 s on two cores), here, so
# that no process compiles them in flight: the plant's and PX4's beside the laws', on two cores,
# then the compiled loop, which calls both.
WARM_PX4 := from mavlink_bridge.px4.kernels import warm_up; warm_up()
WARM_LAWS := from flightstack.control.kernels import warm_up; warm_up()
WARM_UP := from flightstack.runtime.runner import warm_up; print('kernels compiled in %.1f s' % warm_up())

# uv installs the environment (~30 s, where pip takes ~2 min), with pip as the fallback where
# uv cannot be had (--native-tls: the system's certificates, as pip uses them;
# --compile-bytecode: the .pyc files pip writes, without which every process start compiles
# its imports anew, 1.3 s more; compileall does the same for our own packages, which an
# editable install leaves in place: Python recompiles a file edited since, without writing).
# A registry connection that breaks mid-download (seen: a 63 MB wheel cut at 15 MB six times
# over, in 30 s) is retried by each installer (UV_HTTP_RETRIES, pip's --retries and
# --resume-retries), then the whole install up to INSTALL_ATTEMPTS times, a pause between:
# what was downloaded stays in the installers' caches. Only pip is upgraded: uv's --upgrade
# would fetch and unpack every package anew into its cache at each install (2.6 GB each time:
# 28 clean clones had filled a disk with 73 GB). The chatter goes to .venv/install.log, and a
# failure prints its tail.
INSTALL_ATTEMPTS ?= 4
INSTALL_RETRIES ?= 10
UV_INSTALL = UV_HTTP_RETRIES=$(INSTALL_RETRIES) UV_HTTP_TIMEOUT=120 $(BIN)/uv pip install --native-tls \
  --compile-bytecode --python $(BIN)/python --upgrade-package pip pip -e ".[dev]"
PIP_INSTALL = $(BIN)/python -m pip install --retries $(INSTALL_RETRIES) --timeout 60 --upgrade pip \
  && $(BIN)/python -m pip install --retries $(INSTALL_RETRIES) --timeout 60 \
       --resume-retries $(INSTALL_RETRIES) -e ".[dev]"
FAILED = { tail -n 30 $(VENV)/install.log; echo "make: $(1) failed; full log: $(VENV)/install.log"; exit 1; }
$(STAMP): pyproject.toml
	@echo "make: setting up .venv (first run only; log in $(VENV)/install.log) ..."
	@$(PYTHON) -m venv $(VENV)
	@: > $(VENV)/install.log; n=1; \
	 until { { $(BIN)/python -m pip install --retries $(INSTALL_RETRIES) uv && $(UV_INSTALL); } \
	         || { echo "make: uv failed; installing with pip"; $(PIP_INSTALL); }; } >> $(VENV)/install.log 2>&1; do \
	   [ $$n -ge $(INSTALL_ATTEMPTS) ] && $(call FAILED,installing the Python environment ($$n attempts)); \
	   echo "make: installing failed (attempt $$n of $(INSTALL_ATTEMPTS), the registry's connection?); again in $$((15 * n)) s ..."; \
	   sleep $$((15 * n)); n=$$((n + 1)); \
	 done
	@echo "make: compiling the kernels (Numba, once per machine: ~40 s) ..."
	@{ $(BIN)/python -c "$(WARM_PX4)" & px4=$$!; $(BIN)/python -c "$(WARM_LAWS)" \
	   && wait $$px4 && $(BIN)/python -c "$(WARM_UP)"; } >> $(VENV)/install.log 2>&1 \
	  || $(call FAILED,compiling the kernels)
	@$(BIN)/python -m compileall -q dynamics flightstack mavlink_bridge >> $(VENV)/install.log 2>&1
	@touch $(STAMP)

demo: $(STAMP)
	$(BIN)/flightstack demo --out demo_out

# The browser tests need a real browser: Debian's chromium (installed once, when missing).
CHROMIUM_STAMP := $(VENV)/.chromium
$(CHROMIUM_STAMP): $(STAMP)
	@command -v chromium >/dev/null 2>&1 || { echo "make: installing chromium (browser tests; log in $(VENV)/apt.log) ..."; \
	  { apt-get update && DEBIAN_FRONTEND=noninteractive apt-get install -y chromium; } > $(VENV)/apt.log 2>&1 \
	  || { tail -n 20 $(VENV)/apt.log; echo "make: installing chromium failed (needs apt-get and root); full log: $(VENV)/apt.log"; exit 1; }; }
	@touch $(CHROMIUM_STAMP)

# The guide (Sphinx, MyST, furo), read afresh every time (-E) with warnings as errors: a broken
# cross-reference, a missing page or a docstring that does not parse fails the build.
docs: $(STAMP)
	@rm -rf docs/reference/_api
	@$(BIN)/sphinx-build -q -E -W --keep-going -j auto -b html docs docs/_build/html \
	  && echo "make docs: the guide is docs/_build/html/index.html"

# Three passes: everything that is not a wall-clock flight, on three workers (a lockstep flight
# keeps each of its two processes waiting for the other half of the time, so three workers
# fill two cores: 455 s where two took 533 s); then the wall-clock flights, three at a time
# (each keeps the cores mostly idle, ~0.4 of one in all; the deadline flights ask for a
# real-time class); then, one at a time, the real-time tests that flood a link or load every
# core (the browser).  --dist worksteal: a worker that runs out takes half of another's queue
# (the default hands a quarter of the tests out at the start, and one worker ground through
# its share of flights for minutes while the other idled: 690 s against 533 s on two).
# pytest's exit 5 ("no tests collected") fails: a marker that selects nothing is a broken suite.
PYTEST_PASS = $(BIN)/python -m pytest -q $(2) -m "$(1)"; rc=$$?; \
	  if [ $$rc -eq 5 ]; then echo "make test: no tests selected by -m \"$(1)\""; exit 1; fi; \
	  [ $$rc -eq 0 ] || exit $$rc
test: $(STAMP) $(CHROMIUM_STAMP) docs
	@$(call PYTEST_PASS,not realtime,-n 3 --dist worksteal)
	@$(call PYTEST_PASS,realtime and not alone,-n 3 --dist worksteal)
	@$(call PYTEST_PASS,realtime and alone)

lint: $(STAMP)
	$(BIN)/ruff check dynamics flightstack mavlink_bridge tests bench
	$(BIN)/mypy

bench: $(STAMP)
	$(BIN)/python bench/bench_simulator.py
	$(BIN)/python bench/bench_control.py
	$(BIN)/python bench/bench_mavlink.py
	$(BIN)/python bench/bench_campaign.py --quick

# The flight computer's install on a Debian bookworm arm64 userland under QEMU (needs root;
# ~20 min the first time, the userland kept in .pi-check/): bench/pi_check.py says each step.
pi-check: $(STAMP)
	$(BIN)/python bench/pi_check.py --json .pi-check/timings.json

# Numba's kernel caches (beside the sources): a process killed while kernels were being edited
# can leave entries that no longer match their source; `make clean-cache` drops them all.
clean-cache:
	find dynamics flightstack mavlink_bridge \( -name '*.nbi' -o -name '*.nbc' \) -delete

clean: clean-cache
	rm -rf $(VENV) demo_out .pytest_cache docs/_build docs/reference/_api
	rm -rf --one-file-system .pi-check  # never into a mount a killed pi-check left (its /dev, /proc)
