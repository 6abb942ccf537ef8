"""The test suite's own rules: a test module imports shared code from ``test/support/`` (or the
protocol clients), never from another test module or from conftest; a test that uses a fixture
starting processes carries that fixture's marker; every test has a timeout; and no skip can hide
a broken import (no importorskip, no skip on ImportError, every extra the tests use installed by
requirements-dev.txt)."""

from __future__ import annotations

import ast
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from test.support.procs import REPO

TEST = REPO / "test"
# Until the driver-core tests replace them (issue 17, deliverable 1), these real-process simulator
# tests still import helpers from test modules; each entry must go when its file is clean.


def sources() -> list[Path]:
    return sorted([*TEST.glob("*.py"), *(TEST / "support").glob("*.py")])


def imported_modules(path: Path) -> list[str]:
    """Every module ``path`` imports, anywhere in it (relative imports resolved inside test/),
    also in the source of a script kept in a string (a subprocess's)."""
    tree = ast.parse(path.read_text())
    package = "test.support" if path.parent.name == "support" else "test"
    found: list[str] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parent = package.split(".")[:len(package.split(".")) - node.level + 1]
                base = ".".join([*parent, base] if base else parent)
            found += [base] if node.module else [f"{base}.{a.name}" for a in node.names]
            found += [f"{base}.{a.name}" for a in node.names if node.module]
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and "import" in node.value:
            found += re.findall(r"^\s*(?:from|import)\s+([\w.]+)", node.value, re.MULTILINE)
    return found


def forbidden(module: str) -> bool:
    parts = module.split(".")
    return parts[0] == "test" and len(parts) > 1 and (
        parts[1].startswith("test_") or parts[1] == "conftest")


def test_no_test_module_imports_another_test_module_or_conftest() -> None:
    bad: dict[str, list[str]] = {}
    for p in sources():
        if p.name == Path(__file__).name:
            continue                    # its probes below name test modules on purpose
        names = sorted({m for m in imported_modules(p) if forbidden(m)})
        if names:
            bad[p.name] = names
    assert not bad, f"import shared test code from test/support/, not {bad}"


def test_the_import_rule_sees_every_form(tmp_path: Path) -> None:
    """The walk above finds a test module however it is imported (so it cannot pass by missing
    a form)."""
    forms = ["from test.test_bag import x", "import test.test_bag", "from test import test_bag",
             "from .test_bag import x", "from . import conftest", "def f():\n    from test.conftest import y",
             "S = '''\nfrom test.test_bag import joint_state\n'''"]
    for i, code in enumerate(forms):
        p = tmp_path / f"probe_{i}.py"
        p.write_text(code + "\n")
        assert any(forbidden(m) for m in imported_modules(p)), code
    assert not forbidden("test.support.procs") and not forbidden("test.ros_graph_client")


PROBE = """
import time

import pytest


@pytest.fixture
def install(tmp_path):
    raise AssertionError("set up although the test lacks its marker")


def test_unmarked(ros_domain):
    pass


def test_unmarked_through_another_fixture(processes):
    pass


@pytest.mark.ros
def test_marked_ros_but_not_slow(install):
    pass


@pytest.mark.ros
def test_marked(ros_env):
    pass


def test_plain():
    pass


@pytest.mark.timeout(1)
def test_hangs():
    time.sleep(60)
"""


@pytest.fixture(scope="module")
def probe(tmp_path_factory: pytest.TempPathFactory) -> subprocess.CompletedProcess[str]:
    """The probe tests above, run by a pytest of their own that loads this suite's conftest as a
    plugin (and pytest-timeout, as the suite does)."""
    d = tmp_path_factory.mktemp("probe")
    (d / "conftest.py").write_text('pytest_plugins = ["test.conftest"]\n')
    (d / "test_probe.py").write_text(PROBE)
    (d / "pytest.ini").write_text("[pytest]\nmarkers =\n    ros: r\n    slow: s\n")
    return subprocess.run([sys.executable, "-m", "pytest", "-q", "-rA", "-p", "no:cacheprovider",
                           "-p", "timeout", str(d)], cwd=d, capture_output=True, text=True,
                          timeout=120, env={**os.environ, "PYTHONPATH": str(REPO)})


def test_a_process_fixture_without_its_marker_fails_before_it_starts(
        probe: subprocess.CompletedProcess[str]) -> None:
    out = probe.stdout
    assert probe.returncode == 1, out + probe.stderr
    assert "1 failed, 2 passed, 3 errors" in out, out
    assert "test_unmarked uses ros_domain but is not marked `ros`" in out, out
    # the error's own line, and its short summary's too where pytest does not cut it (CI=true)
    lines = [x for x in out.splitlines() if "test_unmarked_through_another_fixture uses" in x]
    assert lines, out
    for line in lines:
        assert "but is not marked `ros`" in line and all(
            f in line for f in ("processes", "ros_env", "ros_domain")), line
    assert "test_marked_ros_but_not_slow uses install but is not marked `slow`" in out, out
    assert "set up although" not in out
    assert "PASSED test_probe.py::test_marked" in out and "PASSED test_probe.py::test_plain" in out


def test_every_test_has_a_timeout(request: pytest.FixtureRequest,
                                  probe: subprocess.CompletedProcess[str]) -> None:
    assert request.config.pluginmanager.hasplugin("timeout")
    assert float(request.config.getini("timeout")) > 0
    assert request.config.getini("timeout_method") == "signal"
    (line,) = [x for x in probe.stdout.splitlines() if x.startswith("FAILED")]
    assert "test_hangs" in line and "Timeout" in line, probe.stdout


def test_no_skip_hides_a_broken_import() -> None:
    """A missing extra may skip (test/support/extras.py), a broken import may not: no
    importorskip (it skips on any ImportError, also one raised inside the package) and no skip
    in an ``except ImportError``."""
    bad = []
    for p in sources():
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, ast.Attribute) and node.attr == "importorskip":
                bad.append(f"{p.name}:{node.lineno} importorskip")
            if isinstance(node, ast.ExceptHandler) and node.type is not None:
                caught = {n.id for n in ast.walk(node.type) if isinstance(n, ast.Name)}
                skips = any(isinstance(n, ast.Attribute) and n.attr in ("skip", "xfail")
                            for b in node.body for n in ast.walk(b))
                if caught & {"ImportError", "ModuleNotFoundError", "Exception"} and skips:
                    bad.append(f"{p.name}:{node.lineno} skips on {sorted(caught)}")
    assert not bad, bad


def test_requirements_dev_installs_every_extra_the_tests_use() -> None:
    """So that no extra's test skips in CI (bench-only extras are not the tests')."""
    setup = ast.parse((REPO / "setup.py").read_text())
    (extras,) = [ast.literal_eval(k.value) for n in ast.walk(setup) if isinstance(n, ast.Call)
                 for k in n.keywords if k.arg == "extras_require"]
    pinned = {re.split(r"[=<>\[ ]", line.strip())[0].lower()
              for line in (REPO / "requirements-dev.txt").read_text().splitlines()
              if line.strip() and not line.startswith(("#", "-"))}
    used = {m for p in sources() for m in imported_modules(p)}
    bench_only = {"rl-baseline"}            # bench/baseline_ppo.py; no test imports skrl
    assert not any(m.split(".")[0] == "skrl" for m in used)
    missing = {extra: [r for r in reqs if re.split(r"[=<>\[ ]", r)[0].lower() not in pinned]
               for extra, reqs in extras.items() if extra not in bench_only}
    assert not any(missing.values()), missing


@pytest.mark.slow
@pytest.mark.timeout(900)   # mypy from a cold cache: about a minute alone, more beside the workers
def test_the_code_is_ruff_and_mypy_clean() -> None:
    """`make lint` as a test: `make test` then runs it on a worker beside the real-process tests."""
    bin_dir = Path(sys.executable).parent
    for tool, *args in (["ruff", "check", "weightlift_ros", "test", "bench"], ["mypy"]):
        r = subprocess.run([str(bin_dir / tool), *args], cwd=REPO, capture_output=True, text=True)
        assert r.returncode == 0, f"{tool}:\n{r.stdout[-6000:]}{r.stderr[-2000:]}"
