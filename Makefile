# The two entry points of the README: `make run` and `make test`. Both set up .venv first.
SHELL := /bin/bash
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
UV := uv==0.13.15
# ROS traffic stays on this machine; a domain of its own per invocation (tests pick their own).
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export ROS_DOMAIN_ID ?= $(shell echo $$(( ($$$$ % 90) + 10 )))

.PHONY: setup run test test-fast lint bench clean

define WARM_JIT
import numpy as np
from weightlift_ros.dynamics import forward_dynamics, inverse_dynamics
from weightlift_ros.engine.imitation import imitation_program
from weightlift_ros.engine.kernel import Kernel
from weightlift_ros.model.world import World
from weightlift_ros.sim.geometry import joint_points
w, z = World.load(), np.zeros(3)
Kernel(w).evaluate(imitation_program(w), 0.5)
forward_dynamics(z, z, z, 0.0), inverse_dynamics(z, z, z, 0.0), joint_points(w.arm.packed(), z)
endef
export WARM_JIT

setup: $(STAMP)

$(STAMP): requirements.txt requirements-dev.txt setup.py setup.cfg package.xml pyproject.toml
	@# The pinned ROS 2 Jazzy wheels carry CPython 3.11 extension modules (_rclpy_pybind11.cpython-311-*).
	@$(PY) -c 'import sys; v = sys.version_info[:2]; sys.exit(0 if v == (3, 11) else f"make: PY=$(PY) is Python {v[0]}.{v[1]}; the ROS 2 Jazzy wheels in requirements.txt need Python 3.11 (e.g. make PY=python3.11 ...)")'
	$(PY) -m venv $(VENV)
	@# uv resolves and downloads in parallel: the same pinned set as pip in a third of the time
	@# (112 s against 37 s here from cold caches). Bytecode is compiled at install, as pip does:
	@# with PYTHONDONTWRITEBYTECODE set, nothing would cache it later.
	$(BIN)/pip install --quiet $(UV)
	$(BIN)/uv pip install --quiet --python $(BIN)/python --compile-bytecode -r requirements-dev.txt
	$(BIN)/uv pip install --quiet --python $(BIN)/python --no-deps -e .
	@# Compile the core's formulas once into numba's on-disk cache (weightlift_ros/**/__pycache__,
	@# keyed on their sources: weightlift_ros/jit.py), as pip compiles bytecode: the trial kernel
	@# alone takes 15-20 s to compile, which the first test run or graph would otherwise pay.
	$(BIN)/python -c "$$WARM_JIT"
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/weightlift graph --config graph_lockstep.yaml --out bags

lint: $(STAMP)
	$(BIN)/ruff check weightlift_ros test bench
	$(BIN)/mypy

# Two xdist workers, tests handed out as workers come free (the slow ones first: test/conftest.py);
# `loadgroup` keeps a module that shares one costly fixture on one worker (test_ray.py: one Ray).
# Each test that joins ROS holds a domain of its own (test/support/procs.py), so the two
# workers' graphs never meet; a real-process test waits mostly on its processes' round trips, so
# two at once on 2 cores take about 1.5x less wall time than one after the other (13 min against
# 20 for the real-process tests here).
# Lint is a test of the suite (test/test_suite_rules.py): mypy's cold minute runs on a worker
# beside the real-process tests rather than before them.
test: $(STAMP)
	$(BIN)/python -m pytest -q -n 2 --dist loadgroup test

# The core alone: no ROS process, no process pool, no build; `make test` runs all.
test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -n 2 --dist loadgroup -m "not ros and not slow" test

bench: $(STAMP)
	$(BIN)/python bench/bench_kernel.py

clean:
	rm -rf $(VENV) build install log
