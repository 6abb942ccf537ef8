"""The optional extras stay optional: the core, its command line and the experiments import
neither gymnasium (the rl extra) nor ray (the ray extra). Runs with or without them."""

from __future__ import annotations

import subprocess
import sys

import pytest

from test.support.procs import REPO


@pytest.mark.slow
def test_core_imports_neither_gymnasium_nor_ray() -> None:
    code = ("import sys, weightlift_ros, weightlift_ros.app.cli, weightlift_ros.run.parallel, "
            "weightlift_ros.engine.kernel, weightlift_ros.experiments.fig5; "
            "from weightlift_ros.app.cli import build_parser; build_parser(); "
            "bad = [m for m in ('gymnasium', 'ray') if m in sys.modules]; "
            "sys.exit(f'imported {bad}' if bad else 0)")
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr + r.stdout
