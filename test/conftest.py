"""Shared test fixtures. ROS traffic stays on loopback: every process a test starts gets
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and a ROS_DOMAIN_ID that no other running test holds."""

from __future__ import annotations

import fcntl
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import IO

import pytest

from weightlift_ros.run.processes import GRACE, Supervisor

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("PYTHONUNBUFFERED", "1")

REPO = Path(__file__).resolve().parent.parent
_LOCK_DIR = Path("/tmp/weightlift_ros_test_domains")
# FastDDS maps a domain to UDP ports 7400 + 250 * id + ...; ids up to 232 stay below 65535.
_DOMAINS = range(120, 232)


def _allocate_domain() -> tuple[int, IO[str]]:
    """An exclusive domain id, held (by an flock) until the returned file is closed; a test
    process that dies releases it."""
    _LOCK_DIR.mkdir(parents=True, exist_ok=True)
    start = os.getpid() % len(_DOMAINS)
    for i in range(len(_DOMAINS)):
        d = _DOMAINS[(start + i) % len(_DOMAINS)]
        f = open(_LOCK_DIR / f"{d}.lock", "w")  # held for the test's life
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.close()
            continue
        return d, f
    raise RuntimeError("no free ROS_DOMAIN_ID for this test")


@pytest.fixture
def ros_domain() -> Iterator[int]:
    """A fresh ROS_DOMAIN_ID, also set in this process's environment for in-process rclpy."""
    d, f = _allocate_domain()
    old = os.environ.get("ROS_DOMAIN_ID")
    os.environ["ROS_DOMAIN_ID"] = str(d)
    try:
        yield d
    finally:
        if old is None:
            os.environ.pop("ROS_DOMAIN_ID", None)
        else:
            os.environ["ROS_DOMAIN_ID"] = old
        f.close()


@pytest.fixture
def ros_env(ros_domain: int) -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["ROS_DOMAIN_ID"] = str(ros_domain)
    env["PYTHONUNBUFFERED"] = "1"
    return env


class Processes:
    """Real processes started by a test, each logged to a file, all stopped at teardown (by the
    process supervisor: SIGINT, a grace period, SIGKILL)."""

    def __init__(self, env: dict[str, str], logdir: Path) -> None:
        self.env = env              # read at each start: a test may change it before one
        self.logdir = logdir
        self.supervisor = Supervisor()

    @property
    def procs(self) -> list[tuple[str, subprocess.Popen[bytes], Path]]:
        """(name, Popen, log file) of each process, in the order started."""
        return [(c.name, c.popen, c.log or self.logdir / f"{c.name}.log")
                for c in self.supervisor]

    def start(self, name: str, argv: list[str], cwd: Path | None = None) -> subprocess.Popen[bytes]:
        return self.supervisor.start(name, argv, env=self.env, cwd=cwd or REPO,
                                     log=self.logdir / f"{name}.log").popen

    def start_module(self, name: str, module: str, *args: str) -> subprocess.Popen[bytes]:
        return self.start(name, [sys.executable, "-m", module, *args])

    def log(self, name: str) -> str:
        for n, _, path in self.procs:
            if n == name:
                return path.read_text(errors="replace")
        raise KeyError(name)

    def stop_all(self, timeout: float = GRACE) -> None:
        self.supervisor.stop(grace=timeout)


@pytest.fixture(scope="module")
def module_graph(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[int, Processes]]:
    """A ROS domain of its own and processes started in it, shared by a module's tests (for a
    node that each test can put back into a known state)."""
    d, f = _allocate_domain()
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(d),
               PYTHONUNBUFFERED="1")
    procs = Processes(env, tmp_path_factory.mktemp("module_graph"))
    try:
        yield d, procs
    finally:
        procs.stop_all()
        f.close()


@pytest.fixture
def processes(ros_env: dict[str, str], tmp_path: Path) -> Iterator[Processes]:
    procs = Processes(ros_env, tmp_path)
    try:
        yield procs
    finally:
        procs.stop_all()
