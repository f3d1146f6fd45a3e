# Two commands on a fresh machine: `make run` and `make test`. Both build .venv themselves.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
SCENARIO ?= velocity-tracking
PYTEST_ARGS ?=
PILOTS ?= 24
SCENARIOS ?= velocity-tracking,backward,stop,long-dsp
JOBS ?= 2
TEST_JOBS ?= 2

.PHONY: all setup run test test-fast bench lint fmt video matrix clean

all: test

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

setup: $(STAMP)

## run: the whole stack with the virtual pilot (lockstep), writing a new
## runs/<scenario>-<time>/report.md (runs/latest links the newest)
run: $(STAMP)
	$(VENV)/bin/telelocomotion run --scenario $(SCENARIO)

## test: every test, including the slow end-to-end ones. First those that share the machine
## (TEST_JOBS at a time, pytest-xdist), then those marked `alone`, one at a time (realtime
## runs, process stacks, wall-clock bounds: docs/architecture.md, "The test suite").
## pytest's 5 (no test selected, e.g. PYTEST_ARGS picks one file) is not a failure.
test: $(STAMP)
	@rc=0; \
	$(PY) -m pytest -n $(TEST_JOBS) --dist worksteal -m "not alone" $(PYTEST_ARGS) || \
		{ r=$$?; [ $$r -eq 5 ] || rc=$$r; }; \
	$(PY) -m pytest -m alone $(PYTEST_ARGS) || { r=$$?; [ $$r -eq 5 ] || rc=$$r; }; \
	exit $$rc

## test-fast: unit tests only
test-fast: $(STAMP)
	$(PY) -m pytest -m "not slow" $(PYTEST_ARGS)

## bench: measure, print a table, write runs/bench.json
bench: $(STAMP)
	$(PY) -m bench

## matrix: PILOTS seeded pilots x SCENARIOS, one-process lockstep runs (JOBS at a time),
## the table in runs/matrix/matrix.md and .json
matrix: $(STAMP)
	$(VENV)/bin/telelocomotion matrix --pilots $(PILOTS) --scenarios $(SCENARIOS) --jobs $(JOBS) --out runs/matrix

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

fmt: $(STAMP)
	$(VENV)/bin/ruff format .
	$(VENV)/bin/ruff check --fix .

## video: runs/latest/video.mp4, 640x360 H.264 with overlays (headless GL: EGL, else OSMesa;
## Debian's libosmesa6 is installed here when neither is there)
video: $(STAMP)
	@$(PY) -c "import ctypes.util as u,sys; sys.exit(0 if u.find_library('EGL') or u.find_library('OSMesa') else 1)" || \
		(apt-get update -qq && apt-get install -y -qq libosmesa6 >/dev/null)
	MUJOCO_GL=$${MUJOCO_GL:-$$($(PY) -c "import ctypes.util as u; print('egl' if u.find_library('EGL') else 'osmesa')")} \
		$(VENV)/bin/telelocomotion video runs/latest

clean:
	rm -rf $(VENV) runs .pytest_cache .ruff_cache .hypothesis
