"""The three-node graph as the graph tests run it: a tiny schedule, the commands that start a
node, waiting on a condition with the processes' logs in the failure, and the check that a graph
run is whole and equal to the in-process run."""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from test.support.procs import REPO, Processes
from weightlift_ros.app.bagtools import evaluate
from weightlift_ros.model.world import World
from weightlift_ros.run.learn import learn_run
from weightlift_ros.run.records import RunFolder
from weightlift_ros.search.schedule import ShapingSchedule
from weightlift_ros.search.trial_record import TrialRecord

WORLD = World.load()
# Two payloads, 3 timing + 6 PD trials each: 18 trials.
TINY = """\
learner:
  ros__parameters:
    seed: 3
    optimizer: srs
    schedule:
      payload_start: 0.0
      payload_step: 0.25
      max_payload: 0.25
      timing_trials: 3
      pd_trials: 6
"""
TRIALS = 18
# One payload, 2 timing + 3 PD trials: 5 trials, for the graph tests whose assertions hold for
# a run of any length (a run equal to its in-process twin, each record served or judged as the
# live run had it); TINY where a run is interrupted part-way, or must still be running when
# something else looks at it, and so needs trials to go.
SHORT = """\
learner:
  ros__parameters:
    seed: 3
    optimizer: srs
    schedule:
      payload_start: 0.0
      payload_step: 0.25
      max_payload: 0.0
      timing_trials: 2
      pd_trials: 3
"""
SHORT_TRIALS = 5
# One payload, 3 timing + 6 PD trials: 9 trials, for the tests that interrupt a run part-way
# (a freeze, a killed node, Ctrl-C) and then let it finish: enough trials left to interrupt, half
# TINY's to finish. TINY stays where the run must cross a payload.
ONE_PAYLOAD = TINY.replace("max_payload: 0.25", "max_payload: 0.0")
ONE_PAYLOAD_TRIALS = 9
GRAPH_CONFIG = REPO / "config" / "graph_lockstep.yaml"


def node_cmd(module: str, *ros_args: str) -> list[str]:
    return [sys.executable, "-c", f"import sys; from {module} import main; sys.exit(main())",
            "--ros-args", *ros_args]


def wait_for(cond: Any, timeout: float, what: str, procs: Processes | None = None) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            logs = "" if procs is None else "\n".join(
                f"--- {n}\n{procs.log(n)[-3000:]}" for n, _, _ in procs.procs)
            raise AssertionError(f"timed out waiting for {what}\n{logs}")
        time.sleep(0.1)


def n_records(folder: RunFolder) -> int:
    return len(folder.records())


def check_run(folder: RunFolder, schedule_file: Path, trials: int = TRIALS) -> list[TrialRecord]:
    """Every trial exactly once and in order, each with a bag that both readers read and that
    `weightlift evaluate` judges as the live run did; the run equals the in-process run."""
    recs = folder.records()
    assert [r.trial for r in recs] == list(range(trials))
    assert (folder.path / "summary.json").exists()
    assert not list((folder.path / "bags").glob(".*"))         # no partial or stale bag left
    for r in recs:
        p = folder.bag_path(r.trial)
        out = evaluate(p, WORLD.task)
        assert out["agrees"] is True, (r.trial, out)
        assert out["outcome"] == r.outcome and abs(out["cost"] - r.cost) <= 1e-9
        assert out["trials_jsonl"]["cost"] == r.cost
        assert r.lost_messages == 0, r
    # The in-process run with the same schedule and seed: the lockstep graph evaluates each trial
    # exactly as the core does, so the search takes the same path.
    schedule = ShapingSchedule.load(str(schedule_file))
    ref = learn_run(WORLD, schedule, seed=3, run=0, out=folder.path.parent / "in_process")
    ref_recs = RunFolder(folder.path.parent / "in_process", 0).records()
    assert ref["trials"] == trials
    for a, b in zip(recs, ref_recs, strict=True):
        assert a.outcome == b.outcome, (a.trial, a.outcome, b.outcome)
        assert abs(a.cost - b.cost) <= 1e-9, (a.trial, a.cost, b.cost)
        assert a.steps == b.steps
        np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-12)
    return recs
