"""The process supervisor (run/processes.py) on real short-lived children: how each ends - by
itself, by SIGINT, by its own SIGINT handler, by SIGKILL after the grace period - and what it
reports; the whole process group is stopped; the output goes where it was sent."""

from __future__ import annotations

import signal
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from weightlift_ros.run import processes
from weightlift_ros.run.processes import Child, exit_status, signal_name

READY_WAIT = 60.0       # s a child may take to start under load (a bound, not a measurement)

SLEEPS = "import time; print('ready', flush=True); time.sleep(600)"
TRAPS = ("import signal, sys, time\n"
         "def bye(*_):\n"
         "    print('cleaned up', flush=True); sys.exit(0)\n"
         "signal.signal(signal.SIGINT, bye)\n"
         "print('ready', flush=True)\n"
         "time.sleep(600)\n")
IGNORES = ("import signal, time\n"
           "signal.signal(signal.SIGINT, signal.SIG_IGN)\n"
           "print('ready', flush=True)\n"
           "time.sleep(600)\n")


def python(code: str) -> list[str]:
    return [sys.executable, "-c", code]


def ready_line() -> tuple[threading.Event, Callable[[str], None]]:
    """An event and the line callback that sets it on a child's ``ready`` line."""
    ready = threading.Event()

    def on_line(line: str) -> None:
        if line == "ready":
            ready.set()

    return ready, on_line


def ready_child(name: str, code: str, supervisor: processes.Supervisor | None = None) -> Child:
    """A child started (by ``supervisor`` if given) and past its ``ready`` line."""
    ready, on_line = ready_line()
    start = processes.start if supervisor is None else supervisor.start
    child = start(name, python(code), on_line=on_line)
    assert ready.wait(READY_WAIT), f"{name} never got ready: {child.lines}"
    return child


def test_a_child_that_exits_by_itself_reports_its_code() -> None:
    child = processes.start("exits", python("import sys; sys.exit(3)"))
    assert child.wait(READY_WAIT) == 3
    assert not child.alive() and child.returncode == 3 and child.status() == "exit code 3"
    assert child.signal() is False              # nothing is signalled once it has ended
    assert child.stop() == 3


def test_sigint_stops_a_sleeping_child() -> None:
    child = ready_child("sleeps", SLEEPS)
    assert child.alive() and child.status() == "running"
    # the grace a bound only (a loaded 2-core machine once let the default 10 s pass: SIGKILL)
    code = child.stop(grace=120.0)
    # Python's default SIGINT handling: KeyboardInterrupt, then it ends by SIGINT
    assert code == -signal.SIGINT and signal_name(code) == "SIGINT"
    assert child.status() == "killed by SIGINT"


def test_a_supervisor_started_with_sigint_ignored_still_stops_its_children_by_sigint() -> None:
    """As a background job of a shell without job control (a script's `cmd &`, a CI step) is
    started: SIGINT ignored. Its children must still take SIGINT as the request to stop."""
    code = ("import signal, sys\n"
            "from weightlift_ros.run import processes\n"
            "assert signal.getsignal(signal.SIGINT) == signal.SIG_IGN\n"
            f"c = processes.start('sleeps', [sys.executable, '-c', {SLEEPS!r}], "
            "on_line=lambda line: print(line, flush=True))\n"
            "while not c.lines: c.wait(0.05)\n"
            "print(c.stop(grace=120.0), flush=True)\n")
    parent = ["sh", "-c", 'trap "" INT; exec "$0" -c "$1"', sys.executable, code]
    out = processes.start("parent", parent, on_line=lambda line: None)
    assert out.wait(2 * READY_WAIT) == 0, out.lines
    assert out.lines[-1] == str(-signal.SIGINT), out.lines


def test_a_child_that_handles_sigint_ends_cleanly_within_the_grace_period() -> None:
    child = ready_child("traps", TRAPS)
    killed: list[str] = []
    codes = processes.stop([child], grace=120.0, on_kill=lambda c: killed.append(c.name))
    assert codes == [0] and killed == []
    assert child.lines[-1] == "cleaned up"


def test_a_child_that_ignores_sigint_is_killed_after_the_grace_period() -> None:
    child = ready_child("ignores", IGNORES)
    killed: list[str] = []
    codes = processes.stop([child], grace=0.3, on_kill=lambda c: killed.append(c.name))
    assert codes == [-signal.SIGKILL] and killed == ["ignores"]
    assert exit_status(codes[0]) == "killed by SIGKILL"


def test_stopping_reaches_the_whole_process_group(tmp_path: Path) -> None:
    pid_file = tmp_path / "grandchild.pid"
    code = ("import subprocess, sys, time\n"
            "g = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(600)'])\n"
            f"open({str(pid_file)!r}, 'w').write(str(g.pid))\n"
            "print('ready', flush=True)\n"
            "g.wait()\n")
    child = ready_child("parent", code)
    grandchild = int(pid_file.read_text())
    assert running(grandchild)
    assert child.stop() == -signal.SIGINT
    deadline = time.monotonic() + READY_WAIT
    while running(grandchild) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not running(grandchild), "the grandchild outlived the stop of its group"


def running(pid: int) -> bool:
    """A live process (not gone, not a zombie waiting for a reaper)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return False
    return state not in ("Z", "X")


def test_output_goes_to_the_log_file_stdout_and_stderr_together(tmp_path: Path) -> None:
    log = tmp_path / "child.log"
    child = processes.start("logs", python(
        "import sys; print('out', flush=True); print('err', file=sys.stderr, flush=True)"),
        log=log)
    assert child.wait(READY_WAIT) == 0 and child.log == log
    assert log.read_text().split() == ["out", "err"]
    with pytest.raises(ValueError, match="not both"):
        processes.start("both", python("pass"), log=log, on_line=print)


def test_the_environment_and_folder_are_the_given_ones(tmp_path: Path) -> None:
    child = processes.start("env", python("import os; print(os.environ['MARK'], os.getcwd())"),
                            env={"MARK": "given"}, cwd=tmp_path, on_line=lambda _line: None)
    assert child.wait(READY_WAIT) == 0
    assert child.stop() == 0                    # an ended child: its last lines read
    assert child.lines == [f"given {tmp_path.resolve()}"]


def test_a_supervisor_stops_by_name_in_order_and_reports_each_code() -> None:
    sup = processes.Supervisor()
    for name, code in (("a", SLEEPS), ("b", TRAPS), ("c", IGNORES)):
        ready_child(name, code, sup)
    assert "b" in sup and "z" not in sup and [c.name for c in sup] == ["a", "b", "c"]
    killed: list[str] = []
    assert sup.stop(["c", "z"], grace=0.3, on_kill=lambda c: killed.append(c.name)) == {
        "c": -signal.SIGKILL}
    assert killed == ["c"] and sup["a"].alive() and sup["b"].alive()
    assert sup.stop(grace=120.0) == {"a": -signal.SIGINT, "b": 0, "c": -signal.SIGKILL}
    with pytest.raises(KeyError):
        sup["z"]


def test_a_name_started_again_is_the_later_child() -> None:
    sup = processes.Supervisor()
    first = sup.start("node", python("import sys; sys.exit(1)"))
    assert first.wait(READY_WAIT) == 1
    again = sup.start("node", python("import sys; sys.exit(0)"))
    assert sup["node"] is again
    assert again.wait(READY_WAIT) == 0
    assert [c.returncode for c in sup] == [1, 0]


@pytest.mark.parametrize(("code", "words", "name"), [
    (0, "exit code 0", None), (2, "exit code 2", None), (130, "exit code 130", None),
    (-9, "killed by SIGKILL", "SIGKILL"), (-15, "killed by SIGTERM", "SIGTERM"),
    (-200, "killed by signal 200", "signal 200")])
def test_a_return_code_in_words(code: int, words: str, name: str | None) -> None:
    assert exit_status(code) == words and signal_name(code) == name
