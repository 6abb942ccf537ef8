"""The exit codes of every weightlift process - ``weightlift`` and its ``graph``, the nodes,
``replay`` - one meaning each (docs/running.md, "Exit codes"; docs/faults.md)."""

from __future__ import annotations

from enum import IntEnum


class ExitCode(IntEnum):
    DONE = 0
    # the learner failed, a checked bag disagrees, the schedule did not end; a node's hot loop
    # failed; a replayed bag not reproduced
    FAILED = 1
    BAD_INPUT = 2       # an argument, a parameter or a file refused; nothing started or written
    # weightlift graph: a node died; the learner: a driver or controller vanished and did not
    # come back within vanished_wait
    NODE_GONE = 3
    OUTPUT = 4          # the output cannot be written (disk full, read-only, no permission)
    # a node: another graph (the learner) or another live driver (the simulator) holds its
    # domain and namespace; weightlift graph passes the learner's on as BAD_INPUT
    NOT_ALONE = 5
    TIMEOUT = 124       # weightlift graph --timeout reached
    INTERRUPTED = 130   # weightlift graph stopped by Ctrl-C (SIGINT) or SIGTERM
