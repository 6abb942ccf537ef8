"""The MuJoCo driver in the real graph: ``weightlift graph --driver mujoco`` (lockstep) runs the
imitation trial and a tiny SRS schedule over ``mujoco_driver`` with the unchanged controller and
learner; every trial's bag is judged as the live run judged it, and the whole run - imitation
switch times, every trial's outcome, cost and parameters - equals the in-process run on the
same MuJoCo plant."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from test.support.graph import SHORT, SHORT_TRIALS
from test.support.procs import REPO
from weightlift_ros.app.bagtools import evaluate
from weightlift_ros.engine.imitation import imitate, imitation_program
from weightlift_ros.mjsim.plant import MujocoPlant
from weightlift_ros.model.world import World
from weightlift_ros.run.learn import learn_run, python_evaluator
from weightlift_ros.run.records import RunFolder
from weightlift_ros.search.schedule import ShapingSchedule

pytestmark = [pytest.mark.ros, pytest.mark.slow]

WORLD = World.load()


@pytest.mark.timeout(600)   # a graph run
def test_graph_over_the_mujoco_driver_learns_and_equals_in_process(
        ros_env: dict[str, str], tmp_path: Path) -> None:
    schedule = tmp_path / "tiny.yaml"
    schedule.write_text(SHORT)
    out = tmp_path / "bags"
    env = {**ros_env, "PYTHONPATH": os.pathsep.join([str(REPO), ros_env.get("PYTHONPATH", "")])}
    r = subprocess.run([sys.executable, "-m", "weightlift_ros.app.cli", "graph", "--driver", "mujoco",
                        "--schedule", str(schedule), "--out", str(out), "--check", "3", "--no-plots",
                        "--json"],
                       env=env, capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-2000:]
    assert "driver mujoco_driver" in r.stdout and "(mujoco physics)" in r.stdout
    info = json.loads(r.stdout.strip().splitlines()[-1])
    assert info["finished"] is True and info["trials"] == SHORT_TRIALS
    assert len(info["checks"]) == 3 and all(c["agrees"] for c in info["checks"])
    folder = RunFolder(out, 0)
    recs = folder.records()
    for rec in recs:
        judged = evaluate(folder.bag_path(rec.trial), WORLD.task)
        assert judged["agrees"] is True, (rec.trial, judged)
        assert rec.lost_messages == 0
    # The imitation trial over the graph is MuJoCo's own, as in-process.
    im = json.loads((folder.path / "imitation.json").read_text())
    assert im["outcome"] == "goal"
    assert im["switch_times"] == imitate(WORLD, plant_factory=MujocoPlant).switch_times
    assert im["switch_times"] != imitate(WORLD).switch_times        # not the core's arm
    # The same run in-process on the MuJoCo plant: the same path through the search.
    program = imitation_program(WORLD, plant_factory=MujocoPlant)
    ref_out = tmp_path / "in_process"
    learn_run(WORLD, ShapingSchedule.load(str(schedule)), seed=3, out=ref_out, program=program,
              evaluator=python_evaluator(WORLD, plant_factory=MujocoPlant))
    ref = RunFolder(ref_out, 0).records()
    assert len(ref) == len(recs) == SHORT_TRIALS
    for a, b in zip(recs, ref, strict=True):
        assert (a.outcome, a.steps) == (b.outcome, b.steps), a.trial
        assert abs(a.cost - b.cost) <= 1e-9, (a.trial, a.cost, b.cost)
        np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-12)
