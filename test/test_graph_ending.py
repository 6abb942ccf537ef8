"""`weightlift graph`'s exit codes mean one thing each, and it says "done" only for a run that
finished with every checked bag agreeing (docs/running.md)."""

from __future__ import annotations

import pytest

from weightlift_ros.app import graph


@pytest.mark.parametrize(("stopped", "learner", "finished", "disagrees", "word", "code"), [
    (None, 0, True, False, "done", 0),
    (None, 0, True, True, "done, but a bag DISAGREES", 1),
    (None, 1, False, False, "the learner failed (exit code 1)", 1),
    (None, -9, False, False, "the learner failed (exit code -9)", 1),    # SIGKILLed
    (None, 0, False, False, "stopped before the schedule ended", 1),      # e.g. max_trials
    (graph.INTERRUPTED, 0, False, False, "interrupted", 130),
    (graph.TIMEOUT, 0, False, False, "stopped at --timeout", 124),
    (graph.NODE_DIED, 0, False, False, "stopped: a node died", 3),
    (None, 3, False, False, "stopped: a node vanished", 3),              # the learner saw it
    (None, 4, False, False, "the learner failed (exit code 4)", 1),      # another graph
])
def test_each_ending_has_its_own_code(stopped: str | None, learner: int, finished: bool,
                                      disagrees: bool, word: str, code: int) -> None:
    got_word, got_code = graph.ending(stopped, learner, finished, disagrees)
    assert got_word.startswith(word) and got_code == code
    assert (got_word == "done") == (code == 0)
