"""The one process supervisor: ``weightlift graph``, ``replay --verify`` and the tests' process
fixtures start and stop their child processes with it.

A child runs in a session of its own, so it leads a process group: a signal to the group reaches
whatever the child started too, and a terminal's Ctrl-C reaches only the supervising process, which
then stops its children in the order it chooses. Stopping is SIGINT to each group (a node's clean
shutdown), one grace period shared by all, then SIGKILL for what is left. How a child ended is its
``Popen`` return code: the exit code, or minus the signal that killed it (:func:`exit_status`
says which in words).
"""

from __future__ import annotations

import os
import signal
import subprocess
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path

GRACE = 10.0            # s between SIGINT and SIGKILL
READER_JOIN = 2.0       # s to wait for a stopped child's last output lines


def signal_name(returncode: int) -> str | None:
    """The signal that ended a process (``"SIGKILL"``), from a negative return code; None for a
    process that exited by itself."""
    if returncode >= 0:
        return None
    try:
        return signal.Signals(-returncode).name
    except ValueError:
        return f"signal {-returncode}"


def exit_status(returncode: int) -> str:
    """A process's return code in words: ``exit code 1`` or ``killed by SIGKILL``."""
    name = signal_name(returncode)
    return f"exit code {returncode}" if name is None else f"killed by {name}"


class Child:
    """One started process: its name, its ``Popen``, its log file (if it writes one) and, when its
    output is read line by line, the lines so far."""

    def __init__(self, name: str, popen: subprocess.Popen[bytes], log: Path | None = None,
                 on_line: Callable[[str], None] | None = None) -> None:
        self.name = name
        self.popen = popen
        self.log = log
        self.lines: list[str] = []
        self.reader: threading.Thread | None = None
        if on_line is not None:
            self.reader = threading.Thread(target=self._read, args=(on_line,),
                                           name=f"output of {name}", daemon=True)
            self.reader.start()

    def _read(self, on_line: Callable[[str], None]) -> None:
        assert self.popen.stdout is not None
        for raw in self.popen.stdout:
            line = raw.decode(errors="replace").rstrip()
            self.lines.append(line)
            on_line(line)

    @property
    def pid(self) -> int:
        return self.popen.pid

    @property
    def returncode(self) -> int | None:
        """None while it runs; then the exit code, or minus the signal that ended it."""
        return self.popen.poll()

    def alive(self) -> bool:
        return self.popen.poll() is None

    def status(self) -> str:
        """``running``, ``exit code N`` or ``killed by SIGNAME``."""
        code = self.popen.poll()
        return "running" if code is None else exit_status(code)

    def signal(self, sig: int = signal.SIGINT) -> bool:
        """Send ``sig`` to the child's process group; False if the child had already ended."""
        if self.popen.poll() is not None:
            return False
        try:
            os.killpg(self.popen.pid, sig)
        except ProcessLookupError:          # it ended between the poll and the signal
            return False
        return True

    def wait(self, timeout: float | None = None) -> int | None:
        """The return code once the child has ended; None if it still runs after ``timeout`` s."""
        try:
            return self.popen.wait(timeout)
        except subprocess.TimeoutExpired:
            return None

    def kill(self) -> int:
        """SIGKILL to the process group, and the return code once it is gone."""
        try:
            os.killpg(self.popen.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        return self.popen.wait()

    def stop(self, grace: float = GRACE) -> int:
        """SIGINT, up to ``grace`` s to end, then SIGKILL; the return code."""
        return stop([self], grace)[0]


def start(name: str, argv: Sequence[str], *, env: Mapping[str, str] | None = None,
          cwd: Path | None = None, log: Path | None = None,
          on_line: Callable[[str], None] | None = None) -> Child:
    """Start ``argv`` as a child in a session of its own, stdin from /dev/null. Its output
    (stdout and stderr together) goes to the file ``log``, or line by line to ``on_line`` (from a
    thread of its own; the lines are also kept in ``Child.lines``), or, with neither, nowhere."""
    if log is not None and on_line is not None:
        raise ValueError("start: a child's output goes to a log file or to on_line, not both")
    env_ = None if env is None else dict(env)
    # SIGINT is how the supervisor asks a child to stop. A process started in the background by a
    # shell without job control (`cmd &` in a script, CI) inherits SIGINT ignored and would pass it
    # on: each child would then sit out the grace period and be killed, never shutting down cleanly.
    restore = _default_sigint if signal.getsignal(signal.SIGINT) == signal.SIG_IGN else None
    if log is not None:
        with open(log, "wb") as out:        # the child holds its own copy of the descriptor
            p = subprocess.Popen(list(argv), env=env_, cwd=cwd, stdin=subprocess.DEVNULL,
                                 stdout=out, stderr=subprocess.STDOUT, start_new_session=True,
                                 preexec_fn=restore)
    else:
        p = subprocess.Popen(list(argv), env=env_, cwd=cwd, stdin=subprocess.DEVNULL,
                             stdout=subprocess.PIPE if on_line else subprocess.DEVNULL,
                             stderr=subprocess.STDOUT, start_new_session=True, preexec_fn=restore)
    return Child(name, p, log, on_line)


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def stop(children: Sequence[Child], grace: float = GRACE,
         on_kill: Callable[[Child], None] | None = None) -> list[int]:
    """Stop ``children`` together: SIGINT to each that still runs, then wait for each until one
    deadline ``grace`` s on; one still running then gets SIGKILL (``on_kill`` is told first).
    Returns their return codes in order."""
    for c in children:
        c.signal(signal.SIGINT)
    deadline = time.monotonic() + grace
    codes = []
    for c in children:
        # a child that stops late still gets a moment, not a SIGKILL the instant it is looked at
        code = c.wait(max(0.1, deadline - time.monotonic()))
        if code is None:
            if on_kill is not None:
                on_kill(c)
            code = c.kill()
        if c.reader is not None:
            c.reader.join(timeout=READER_JOIN)
        codes.append(code)
    return codes


class Supervisor:
    """Children started one by one and stopped together (by name, or all)."""

    def __init__(self) -> None:
        self.children: list[Child] = []

    def start(self, name: str, argv: Sequence[str], *, env: Mapping[str, str] | None = None,
              cwd: Path | None = None, log: Path | None = None,
              on_line: Callable[[str], None] | None = None) -> Child:
        child = start(name, argv, env=env, cwd=cwd, log=log, on_line=on_line)
        self.children.append(child)
        return child

    def __iter__(self) -> Iterator[Child]:
        return iter(self.children)

    def __contains__(self, name: object) -> bool:
        return any(c.name == name for c in self.children)

    def __getitem__(self, name: str) -> Child:
        """The child last started under ``name``."""
        for c in reversed(self.children):
            if c.name == name:
                return c
        raise KeyError(name)

    def stop(self, names: Sequence[str] | None = None, grace: float = GRACE,
             on_kill: Callable[[Child], None] | None = None) -> dict[str, int]:
        """:func:`stop` on the children of ``names`` (in that order; default: all, in the order
        started); their return codes by name."""
        chosen = (list(self.children) if names is None else
                  [c for n in names for c in self.children if c.name == n])
        return {c.name: code for c, code in zip(chosen, stop(chosen, grace, on_kill), strict=True)}
