# The two entry points of the README: `make run` and `make test`. Both set up .venv first
# (`make run` what it runs on, `make test` also the tests' tools).
SHELL := /bin/bash
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
RUN_STAMP := $(VENV)/.installed-run
BASE_STAMP := $(VENV)/.installed-base
UV := uv==0.13.15
WORKERS ?= 2
# ROS traffic stays on this machine; a domain of its own per invocation (tests pick their own).
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export ROS_DOMAIN_ID ?= $(shell echo $$(( ($$$$ % 90) + 10 )))
# Every process make starts caches the bytecode of what it imports, once, in .venv (and the
# repository's __pycache__, ignored by git), whatever the caller's PYTHONDONTWRITEBYTECODE (CI
# sets it): the runtime set is compiled at install (every node and test imports from it), the
# tests' tools on first import - compiling all of theirs at install (Ray, the URDF check's
# networkx and OpenGL: 7 000 modules, a few hundred of them imported) took 5-8 s.
unexport PYTHONDONTWRITEBYTECODE

.PHONY: setup run test test-fast lint bench clean


setup: $(STAMP)

# Three stamps: the runtime set (`.installed-base`: 12 s to install from cold caches), then
# `make run` compiles the graph's formulas on it, and `make test` adds the tests' tools (Ray, the
# build check: 8 s more) while it compiles all of them, in separate processes at once.
$(BASE_STAMP): requirements.txt setup.py setup.cfg package.xml pyproject.toml
	@# The pinned ROS 2 Jazzy wheels carry CPython 3.11 extension modules (_rclpy_pybind11.cpython-311-*).
	@$(PY) -c 'import sys; v = sys.version_info[:2]; sys.exit(0 if v == (3, 11) else f"make: PY=$(PY) is Python {v[0]}.{v[1]}; the ROS 2 Jazzy wheels in requirements.txt need Python 3.11 (e.g. make PY=python3.11 ...)")'
	$(PY) -m venv $(VENV)
	@# uv resolves and downloads in parallel: the same pinned set as pip in a third of the time
	@# (112 s against 20 s here from cold caches, both compiling bytecode at install).
	$(BIN)/pip install --quiet $(UV)
	$(BIN)/uv pip install --quiet --python $(BIN)/python --compile-bytecode -r requirements.txt
	$(BIN)/uv pip install --quiet --python $(BIN)/python --no-deps -e .
	@# The package's own modules compiled before any process imports them: the first graph's
	@# nodes (or the suite's first processes) would all compile them at once, 0.15 s each.
	$(BIN)/python -m compileall -q weightlift_ros
	touch $(BASE_STAMP)

# Compile the core's formulas once into numba's on-disk cache (weightlift_ros/**/__pycache__,
# keyed on their sources: weightlift_ros/jit.py), as pip compiles bytecode: the plant's step and
# the trial kernel take 6 s to compile, which every node of the first graph would pay.
$(RUN_STAMP): $(BASE_STAMP)
	$(BIN)/python -m weightlift_ros.warm graph
	touch $(RUN_STAMP)

# The tests' tools, and every formula compiled (the graph's; the homing move's, 14 s, which each
# test worker would pay; the envs'), three processes beside the install on 2 cores: this recipe
# 22-26 s where one step after the other took 34 (weightlift_ros/warm.py). The bytecode of the
# tools that tests import in other processes or late (Ray's workers, the URDF check's), by
# importing them once.
# Last, pytest's assertion-rewritten test modules, cached once before the workers start rather
# than by each of them at once. Collecting imports the graph's formulas: after their compile.
$(STAMP): $(BASE_STAMP) requirements-dev.txt
	$(BIN)/python -m weightlift_ros.warm homing & homing=$$!; \
	$(BIN)/python -m weightlift_ros.warm graph & graph=$$!; \
	$(BIN)/uv pip install --quiet --python $(BIN)/python -r requirements-dev.txt \
	  && { $(BIN)/python -c "import ray, yourdfpy, pinocchio" & tools=$$!; } \
	  && wait $$graph && $(BIN)/python -m weightlift_ros.warm envs \
	  && $(BIN)/python -m pytest -q --collect-only -p no:cacheprovider test > /dev/null; \
	done=$$?; wait $$homing && wait $$tools && [ $$done = 0 ]
	touch $(RUN_STAMP) $(STAMP)

run: $(RUN_STAMP)
	$(BIN)/weightlift graph --config graph_lockstep.yaml --out bags

lint: $(STAMP)
	$(BIN)/ruff check weightlift_ros test bench
	$(BIN)/mypy

# Two xdist workers (WORKERS=...), tests handed out as workers come free (the slow ones first:
# test/conftest.py); `loadgroup` keeps a module that shares one costly fixture on one worker
# (test_ray.py: one Ray). Each test that joins ROS holds a domain of its own
# (test/support/procs.py), so the workers' graphs never meet. The suite is CPU-bound (the cores
# busy 85 % of the time: docs/architecture.md): a third worker gave 2-3 % (315 s of pytest
# against 321-333) and, beside the CPU hog, the load at which two tests' races showed.
# Lint is a test of the suite (test/test_suite_rules.py): mypy's cold minute runs on a worker
# beside the real-process tests rather than before them.
test: $(STAMP)
	$(BIN)/python -m pytest -q -n $(WORKERS) --dist loadgroup test

# The core alone: no ROS process, no process pool, no build; `make test` runs all.
test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -n 2 --dist loadgroup -m "not ros and not slow" test

bench: $(STAMP)
	$(BIN)/python bench/bench_kernel.py

clean:
	rm -rf $(VENV) build install log
