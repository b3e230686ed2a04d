# The two commands of the README: `make run` (the main job) and `make test` (the suite).
# Both install what they need first, into .venv, from the project's own files.

# The interpreter .venv is built with: scripts/pick-python says which and why.
PYTHON ?= $(or $(shell scripts/pick-python),python3)
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# The loop's modules compiled by mypyc (common/compiled.py says which and how the pure Python is
# chosen instead); rebuilt when one of their sources changes.
COMPILED := build/compiled.json
COMPILED_SOURCES := $(shell HIL_PURE_PYTHON=1 $(PYTHON) -c 'import sys; sys.path.insert(0, "."); \
	from common.compiled import MODULES, source_path; print(" ".join(str(source_path(m)) for m in MODULES))')

.PHONY: install run test bench bench-acceptance bench-acceptance-spread bench-drivers bench-logs bench-observers bench-ui bench-failsafes bench-chart \
	bench-initial-heading bench-rough-water bench-actuators bench-gcs bench-speed bench-platform bench-sweep bench-turns instructions clean

install: $(STAMP) $(COMPILED)

$(STAMP): pyproject.toml scripts/install-system-packages
	@scripts/install-system-packages
	@if test -x $(BIN)/python; then \
	    want=$$($(PYTHON) -c 'import os, sys; print(os.path.realpath(sys.executable))'); have=$$(realpath $(BIN)/python); \
	    test "$$want" = "$$have" || echo "make: .venv runs $$have, not $$want; 'make clean install' rebuilds it"; \
	else echo "make: building .venv with $(PYTHON)"; $(PYTHON) -m venv $(VENV); fi
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test,compile]'
	@touch $(STAMP)

$(COMPILED): $(STAMP) scripts/build-compiled common/compiled.py $(COMPILED_SOURCES)
	$(BIN)/python scripts/build-compiled

# The main job: the simulated boat with the terminal UI (headless, with a summary, without a terminal).
run: install
	$(BIN)/hil sim

# One pytest worker per core (pytest-xdist); a test file's tests share a worker, so a module's
# fixtures are built once.
test: install
	$(BIN)/python -m pytest -n auto --dist loadfile

# Long sweep: the default mission over sea states 0-3 and seeds 1-5, swept REPEAT times (docs/benchmarks.md,
# section "missions"; each row is its fastest repeat, and the repeats must agree bit for bit apart from
# the wall-clock fields).  ~2 min a sweep.
REPEAT ?= 3
bench: install
	$(BIN)/python -m hil.bench.missions --seeds 1 2 3 4 5 --sea-states 0 1 2 3 --repeat $(REPEAT)

# Every estimator (STO, SMO, KF, alpha-beta, Levant, finite difference, receiver) against truth.
bench-observers: install
	$(BIN)/python -m hil.bench.observers --seeds 3
	$(BIN)/python -m hil.bench.observers --plant link --seeds 3 --section observers-link

# Field-log numbers: replay speed, replay memory for 1-minute and 1-hour logs, log size, lateness.
bench-logs: install
	$(BIN)/python -m hil.bench.logs

# Driver decode cost and the drivers' share of a 100 Hz tick (docs/benchmarks.md).
bench-drivers: install
	$(BIN)/python -m hil.bench.drivers

# The cockpit: loop lateness with the UI plotting vs headless (10 min each), e-stop latency, UI CPU.
bench-ui: install
	$(BIN)/python -m hil.bench.ui --minutes 10

# Time from each injected fault to its action, recovery to Safe (docs/benchmarks.md).
bench-failsafes: install
	$(BIN)/python -m hil.bench.failsafes --seeds 3

# The chart engine against python-statemachine's StateChart: cost per tick and per event.
bench-chart: install
	$(BIN)/python -m hil.bench.chart

# Fig. 4-1: the initial-heading leg at 117.34, -126.57 and 142 deg, sea state 2, seeds 1-10.
bench-initial-heading: install
	$(BIN)/python -m hil.bench.initial_heading --seeds 10

# The rough-water detector: the initial-heading leg's heading wobble by sea state, seeds 11-90 (~3 min).
bench-rough-water: install
	$(BIN)/python -m hil.bench.rough_water

# Speed and real time in one run: simulation and replay speed, log size, lateness at 100 Hz and 1 kHz
# alone and with a CPU load, observer and NMEA costs (docs/benchmarks.md). 4 x MINUTES of wall clock + ~4 min.
MINUTES ?= 10
bench-speed: install
	$(BIN)/python -m hil.bench.speed --minutes $(MINUTES)

# The machine's own wake-up latency on the wall clock (cyclictest, as the loop is scheduled), the floor
# under the stack's lateness in bench-speed (docs/benchmarks.md).  4 x MINUTES of wall clock.
bench-platform: install
	$(BIN)/python -m hil.bench.platform --minutes $(MINUTES)

# Instructions a tick (callgrind: exact, not moved by the host's load), simulation and replay,
# with and without recording (docs/speed.md).  ~6 min; needs valgrind.
instructions: install
	$(BIN)/python scripts/count-instructions

# Ground stations: telemetry cost per tick, termination latency, mission upload time (docs/benchmarks.md).
bench-gcs: install
	$(BIN)/python -m hil.bench.gcs

# hil sweep: Dask against Ray (start-up, overhead per run, memory), 1000 runs embedded and on a
# two-worker cluster joined by --address (docs/sweeps.md).  ~20 min; installs Ray for the comparison.
bench-sweep: install
	$(BIN)/python -m pip install --quiet -e '.[sweep,sweep-ray]'
	$(BIN)/python -m hil.bench.sweep

# Issue 15: the canonical missions (90/145/180 deg turns, lawnmowers, a random route) on the planned
# path, SS 0-3, seeds 1-5; the polyline guidance at SS 2 (the "before"); sea state 4 (docs/benchmarks.md).
bench-turns: install
	$(BIN)/python -m hil.bench.turns --seeds 1 2 3 4 5 --sea-states 0 1 2 3 --jobs 2
	$(BIN)/python -m hil.bench.turns --seeds 1 2 3 4 5 --sea-states 2 --turns polyline --jobs 2 --section turns-polyline
	$(BIN)/python -m hil.bench.turns --seeds 1 2 3 --sea-states 4 --jobs 2 --section turns-ss4

# Issue 15's targets over the suite (seeds 1-5) and RANDOM generated random missions, SS 0-3, by
# hil sweep (hours: a random mission is 2-4 km; RANDOM=200 is the issue's set, ~9 h of CPU here).
RANDOM ?= 200
bench-acceptance: install
	$(BIN)/python -m hil.bench.acceptance --random $(RANDOM) -o logs/acceptance

# RANDOM more random missions (seeds 11 on: section acceptance has seeds 1-10), each at one sea state: more
# routes in the time (~40 s of a core each; RANDOM=200 is ~80 min here).
bench-acceptance-spread: install
	$(BIN)/python -m hil.bench.acceptance --no-suite --random $(RANDOM) --random-from 11 --spread \
		-o logs/acceptance --section acceptance-spread

# Throttle-arm and wheel activity in Tracking (rate, direction changes, travel), SS 2, seed 2; again with the
# surge SMC fed the unfiltered speed (section actuators-unfiltered).
bench-actuators: install
	$(BIN)/python -m hil.bench.actuators --seeds 2 --sea-state 2
	$(BIN)/python -m hil.bench.actuators --seeds 2 --sea-state 2 --config configs/controllers/surge_speed_unfiltered.toml --section actuators-unfiltered

clean:
	rm -rf $(VENV) *.egg-info .pytest_cache build
	find common drivers observers supervisor hil -name '*.so' -delete
