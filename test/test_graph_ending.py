"""`weightlift graph`'s exit codes mean one thing each, and it says "done" only for a run that
finished with every checked bag agreeing (docs/running.md)."""

from __future__ import annotations

from pathlib import Path

import pytest

from weightlift_ros.app import graph_ending
from weightlift_ros.run.exit_codes import ExitCode
from weightlift_ros.run.processes import exit_status


@pytest.mark.parametrize(("stopped", "learner", "finished", "disagrees", "word", "code"), [
    (None, 0, True, False, "done", 0),
    (None, 0, True, True, "done, but a bag DISAGREES", 1),
    (None, 1, False, False, "the learner failed (exit code 1)", 1),
    (None, -9, False, False, "stopped: the learner died (killed by SIGKILL)", 3),
    (None, 2, False, False, "the learner refused its input", 2),
    (None, 4, False, False, "the learner could not write its output", 4),
    (None, 0, False, False, "stopped before the schedule ended", 1),      # e.g. max_trials
    (graph_ending.INTERRUPTED, 0, False, False, "interrupted", 130),
    (graph_ending.TIMEOUT, 0, False, False, "stopped at --timeout", 124),
    (graph_ending.NODE_DIED, 0, False, False, "stopped: a node died", 3),
    (None, 3, False, False, "stopped: a node vanished", 3),              # the learner saw it
    (None, 5, False, False, "the learner found another graph here", 2),  # another graph
])
def test_each_ending_has_its_own_code(stopped: str | None, learner: int, finished: bool,
                                      disagrees: bool, word: str, code: int) -> None:
    got_word, got_code = graph_ending.ending(stopped, learner, finished, disagrees)
    assert got_word.startswith(word) and got_code == code
    assert (got_word == "done") == (code == 0)


def test_a_dead_node_and_the_learners_reason_are_named() -> None:
    word, code = graph_ending.ending(graph_ending.NODE_DIED, 0, False, False,
                              died=f"the simulator died ({exit_status(-9)})")
    assert (word, code) == ("stopped: the simulator died (killed by SIGKILL)", 3)
    word, code = graph_ending.ending(None, 4, False, False, why="cannot write the output: disk full")
    assert word.endswith(": cannot write the output: disk full") and code == 4


def test_the_learners_error_line_is_found_in_its_output() -> None:
    lines = ["[INFO] [1.0] [learner]: run 0 ...",
             "[ERROR] [1765.2] [learner]: trial 3: not decided within 60 s", "bye"]
    assert graph_ending.error_line(lines) == "trial 3: not decided within 60 s"
    assert graph_ending.error_line(["learner: error: cannot write the output: disk full"]) == (
        "cannot write the output: disk full")
    assert graph_ending.error_line(["all fine"]) == ""


def test_the_exit_code_table_is_the_one_docs_running_md_describes() -> None:
    """Every code of the docs' table is in ExitCode and the other way round (5 is a node's only,
    which `weightlift graph` passes on as 2: the docs say so below the table)."""
    doc = (Path(__file__).resolve().parent.parent / "docs" / "running.md").read_text()
    table = doc.split("### Exit codes", 1)[1].split("\n\n| code |", 1)[1].split("\n\n", 1)[0]
    documented = {int(row.split("|")[1]) for row in table.splitlines()[2:]}
    assert documented == {int(c) for c in ExitCode} - {ExitCode.NOT_ALONE}
    assert "and 5 when another graph holds its domain and namespace" in doc
