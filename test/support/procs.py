"""Real processes for a test: an exclusive ROS domain and processes started in it, each logged to
a file and all stopped at teardown. The fixtures over these are in ``test/conftest.py``."""

from __future__ import annotations

import fcntl
import os
import subprocess
import sys
from pathlib import Path
from typing import IO

from weightlift_ros.run.processes import GRACE, Supervisor

REPO = Path(__file__).resolve().parents[2]
_LOCK_DIR = Path("/tmp/weightlift_ros_test_domains")
# FastDDS maps a domain to UDP ports 7400 + 250 * id + ...; ids up to 232 stay below 65535.
DOMAINS = range(120, 232)


def allocate_domain() -> tuple[int, IO[str]]:
    """An exclusive domain id, held (by an flock) until the returned file is closed; a test
    process that dies releases it."""
    _LOCK_DIR.mkdir(parents=True, exist_ok=True)
    start = os.getpid() % len(DOMAINS)
    for i in range(len(DOMAINS)):
        d = DOMAINS[(start + i) % len(DOMAINS)]
        f = open(_LOCK_DIR / f"{d}.lock", "w")  # held for the test's life
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.close()
            continue
        return d, f
    raise RuntimeError("no free ROS_DOMAIN_ID for this test")


def ros_environment(domain: int) -> dict[str, str]:
    """This process's environment with ROS traffic on loopback in ``domain``."""
    return dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(domain),
                PYTHONUNBUFFERED="1")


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

    def exit_code(self, name: str, timeout: float) -> int:
        """The exit code of process ``name`` once it ends; a test failure that shows its log if
        it is still running after ``timeout`` s (a bare TimeoutExpired would hide why)."""
        popen = next(p for n, p, _ in self.procs if n == name)
        try:
            return popen.wait(timeout)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"{name} still running after {timeout:.0f} s; its log:\n"
                                 f"{self.log(name)[-6000:]}") from None

    def stop_all(self, timeout: float = GRACE) -> None:
        self.supervisor.stop(grace=timeout)
