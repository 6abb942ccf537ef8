"""How a ``weightlift graph`` run ended: why it was stopped early, what the learner's exit code
means for the graph's, and the words of its last line (docs/running.md, "Exit codes")."""

from __future__ import annotations

from collections.abc import Sequence

from weightlift_ros.run.exit_codes import ExitCode
from weightlift_ros.run.processes import exit_status

# Why a graph run was stopped early.
INTERRUPTED, TIMEOUT, NODE_DIED = "interrupted", "timeout", "node died"


def ending(stopped: str | None, learner_code: int | None, finished: bool,
           disagrees: bool, died: str = "", why: str = "") -> tuple[str, int]:
    """The last line's first words and the exit code: ``done`` (0) only for a schedule that ended
    with every checked bag agreeing; Ctrl-C 130, ``--timeout`` 124, a node that died 3 (``died``
    says which and how: ``the simulator died (killed by SIGKILL)``), the learner refusing its
    input 2, its output unwritable (disk full) 4, a failed learner, a disagreeing bag or an
    unfinished schedule 1. ``why``: the learner's own error line, appended to a failure."""
    because = f": {why}" if why else ""
    if stopped == INTERRUPTED:
        return "interrupted", ExitCode.INTERRUPTED
    if stopped == TIMEOUT:
        return "stopped at --timeout", ExitCode.TIMEOUT
    if stopped == NODE_DIED:
        return f"stopped: {died or 'a node died'}", ExitCode.NODE_GONE
    if learner_code is not None and learner_code < 0:
        return f"stopped: the learner died ({exit_status(learner_code)})", ExitCode.NODE_GONE
    if learner_code == ExitCode.BAD_INPUT:
        return f"the learner refused its input{because}", ExitCode.BAD_INPUT
    if learner_code == ExitCode.OUTPUT:
        return f"the learner could not write its output{because}", ExitCode.OUTPUT
    if learner_code == ExitCode.NODE_GONE:          # a driver or controller vanished
        return f"stopped: a node vanished{because}", ExitCode.NODE_GONE
    if learner_code == ExitCode.NOT_ALONE:          # another graph in its domain and namespace
        return f"the learner found another graph here{because}", ExitCode.BAD_INPUT
    if learner_code:
        return f"the learner failed ({exit_status(learner_code)}){because}", ExitCode.FAILED
    if disagrees:
        return "done, but a bag DISAGREES with the live run", ExitCode.FAILED
    if not finished:
        return "stopped before the schedule ended", ExitCode.FAILED
    return "done", ExitCode.DONE


def error_line(lines: Sequence[str]) -> str:
    """The learner's last error line (its own ``learner: error:`` or a ROS ``[ERROR]`` log), its
    cause only; empty if it printed none."""
    for line in reversed(lines):
        if line.startswith("learner: error: "):
            return line.removeprefix("learner: error: ")
        if "[ERROR]" in line:
            return line.rsplit("]: ", 1)[-1]
    return ""
