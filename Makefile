# Kinematic calibration pipeline — entry points.
#   make all    set up the environment, generate default recordings if raw/ is empty, run everything
#   make test   set up the environment and run the test suite (slow tests only in CI / make test-all)
#   make bench  run the benchmarks (tables printed, JSON in reports/benchmarks/)
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# one BLAS thread per process: the work is parallelised by dask, not inside numpy
export OMP_NUM_THREADS ?= 1
export OPENBLAS_NUM_THREADS ?= 1
export MKL_NUM_THREADS ?= 1
export MPLBACKEND ?= Agg

.PHONY: setup all test test-all bench clean raw

setup: $(STAMP)

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test,plan]'
	@touch $(STAMP)
	@echo "environment ready in $(VENV)/"

all: setup
	$(PY) -m cobot_calib all

test: setup
	$(PY) -m pytest -n 2 --dist loadfile tests

# every test, the slow fault campaign included (what CI runs: CI=true)
test-all: setup
	RUN_SLOW=1 $(PY) -m pytest -n 2 --dist loadfile tests

raw: setup
	$(PY) -m cobot_calib simulate --raw raw/

bench: setup
	@mkdir -p reports/benchmarks
	$(PY) benchmarks/_run_all.py

clean:
	rm -rf processed reports .pytest_cache .hypothesis
	find raw -mindepth 1 -maxdepth 1 ! -name README.md -exec rm -rf {} +
