"""Namespaces and one graph per domain and namespace, with real processes (docs/interfaces.md):

- two lockstep graphs in one ROS domain under /arm1 and /arm2 learn at the same time, and each
  one's records equal its solo run (the lockstep graph's solo run is the in-process run with the
  same seed, test_learner_graph); their bags name the topics canonically and carry the namespace;
- a third ``weightlift graph`` into /arm1 of that domain is refused in one line before it starts;
- a second controller beside a graph: the learner refuses to start, a second simulator refuses
  to start, each in one line naming the node, the domain and namespace, and how to move.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from test.support.graph import (
    GRAPH_CONFIG,
    ONE_PAYLOAD,
    ONE_PAYLOAD_TRIALS,
    SHORT,
    TINY,
    TRIALS,
    WORLD,
    node_cmd,
    wait_for,
)
from test.support.procs import Processes
from weightlift_ros.rosio import bag_reader, contract
from weightlift_ros.run.learn import learn_run
from weightlift_ros.run.records import RunFolder
from weightlift_ros.search.schedule import ShapingSchedule

pytestmark = [pytest.mark.ros, pytest.mark.slow]

WEIGHTLIFT = str(Path(sys.executable).parent / "weightlift")
# what a record holds that depends on the wall clock or the transport, not on the search
TIMING = {"t0_ns", "samples", "wall_time"}


def graph_argv(schedule: Path, out: Path, ns: str) -> list[str]:
    return [WEIGHTLIFT, "graph", "--schedule", str(schedule), "--out", str(out), "--namespace", ns,
            "--quiet", "--check", "1", "--no-plots", "--json"]


def comparable(folder: RunFolder) -> list[dict[str, object]]:
    return [{k: v for k, v in json.loads(line).items() if k not in TIMING}
            for line in folder.trials_file.read_text().splitlines()]


@pytest.mark.timeout(900)   # two graphs at once
def test_two_namespaced_graphs_share_a_domain_and_equal_their_solo_runs(
        ros_env: dict[str, str], tmp_path: Path) -> None:
    schedules = {}
    # /arm1 must still be running when the third graph has started and looks: TINY's 18 trials
    # (a quiet machine runs ONE_PAYLOAD's 9 in seconds, and beside a CPU hog the third graph's
    # three processes once took longer to start than /arm1 took to finish them)
    trials = {"arm1": TRIALS, "arm2": ONE_PAYLOAD_TRIALS}
    for ns, seed, text in (("arm1", 3, TINY), ("arm2", 4, ONE_PAYLOAD)):   # other seeds: crossed
        schedules[ns] = tmp_path / f"{ns}.yaml"                             # streams would show
        schedules[ns].write_text(text.replace("seed: 3", f"seed: {seed}"))
    procs = {ns: subprocess.Popen(graph_argv(schedules[ns], tmp_path / ns, ns), env=ros_env,
                                  stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                  start_new_session=True, cwd=tmp_path)
             for ns in schedules}
    try:
        # A third graph into /arm1 of the same domain, once the first one's nodes are up.
        folder1 = RunFolder(tmp_path / "arm1", 0)
        wait_for(lambda: len(folder1.records()) >= 1 or procs["arm1"].poll() is not None, 300,
                 "a first trial in /arm1")
        assert procs["arm1"].poll() is None, procs["arm1"].communicate()[0][-4000:]
        third = subprocess.run(graph_argv(schedules["arm1"], tmp_path / "third", "arm1"),
                               env=ros_env, capture_output=True, text=True, timeout=120)
        assert third.returncode == 2, (f"/arm1 still running after it: {procs['arm1'].poll() is None}\n"
                                       + third.stdout[-2000:] + third.stderr[-2000:])
        err = third.stderr.strip().splitlines()
        assert len(err) == 1, third.stderr
        assert f"ROS_DOMAIN_ID={ros_env['ROS_DOMAIN_ID']}, namespace /arm1 already has" in err[0]
        assert "/arm1/arm_simulator" in err[0] and "--namespace" in err[0]
        assert not (tmp_path / "third").exists()
        outs = {ns: p.communicate(timeout=900)[0] for ns, p in procs.items()}
    finally:
        # A failed assertion leaves the graphs running: SIGINT first, so each `weightlift graph`
        # stops its nodes (a SIGKILL of the command alone would leave them running, orphaned).
        running = [p for p in procs.values() if p.poll() is None]
        for p in running:
            p.send_signal(signal.SIGINT)
        for p in running:
            try:
                p.communicate(timeout=60)
            except subprocess.TimeoutExpired:
                p.kill()
                p.communicate()
    for ns, seed in (("arm1", 3), ("arm2", 4)):
        assert procs[ns].returncode == 0, outs[ns][-4000:]
        info = json.loads(outs[ns].strip().splitlines()[-1])
        assert info["namespace"] == f"/{ns}" and info["trials"] == trials[ns]
        assert info["ros_domain_id"] == int(ros_env["ROS_DOMAIN_ID"])
        folder = RunFolder(tmp_path / ns, 0)
        # the solo run: the same schedule and seed, in process
        ref = learn_run(WORLD, ShapingSchedule.load(str(schedules[ns])), seed=seed, run=0,
                        out=tmp_path / f"{ns}_solo")
        assert ref["trials"] == trials[ns]
        solo = RunFolder(tmp_path / f"{ns}_solo", 0)
        mine, theirs = folder.records(), solo.records()
        for a, b in zip(mine, theirs, strict=True):
            assert (a.trial, a.outcome, a.steps, a.payload) == (b.trial, b.outcome, b.steps,
                                                                b.payload)
            assert abs(a.cost - b.cost) <= 1e-9 and a.x == pytest.approx(b.x, abs=1e-12)
            assert a.lost_messages == 0
        # A bag names its topics canonically and says which namespace it came from.
        bag = bag_reader.Bag.open(folder.bag_path(0))
        assert set(contract.RECORDED) <= set(bag.topics)
        assert bag.info["custom_data"][contract.CUSTOM_PREFIX + "namespace"] == json.dumps(f"/{ns}")
    # The two graphs with other seeds took other paths: they did not drive each other's arm.
    assert comparable(RunFolder(tmp_path / "arm1", 0)) != comparable(RunFolder(tmp_path / "arm2", 0))


def test_a_second_controller_or_simulator_is_refused(processes: Processes, tmp_path: Path,
                                                     ros_env: dict[str, str]) -> None:
    cfg = str(GRAPH_CONFIG)
    schedule = tmp_path / "tiny.yaml"
    schedule.write_text(SHORT)
    mine = tmp_path / "learner.yaml"
    mine.write_text(f"learner:\n  ros__parameters:\n    output_dir: {tmp_path / 'out'}\n")
    sim = processes.start("simulator", node_cmd("weightlift_ros.nodes.simulator",
                                                "--params-file", cfg))
    processes.start("controller", node_cmd("weightlift_ros.nodes.controller", "--params-file", cfg))
    processes.start("controller2", node_cmd("weightlift_ros.nodes.controller", "--params-file", cfg))
    wait_for(lambda: "hot subscriptions" in processes.log("controller2"), 60, "the controllers",
             processes)
    # Both controllers as another process sees them (the presence probe of `weightlift graph`):
    # what the learner is to refuse is then in the graph when it joins, not still joining.
    from weightlift_ros.app.graph_domain import seen_nodes

    d = int(ros_env["ROS_DOMAIN_ID"])
    wait_for(lambda: seen_nodes(ros_env, [d])[d].count(("/", "motor_program")) == 2, 120,
             "a probe to see both controllers", processes)
    processes.start("learner", node_cmd(
        "weightlift_ros.nodes.learner", "--params-file", cfg, "--params-file", str(schedule),
        "--params-file", str(mine)))
    assert processes.exit_code("learner", 300) == 5, processes.log("learner")
    lines = [ln for ln in processes.log("learner").splitlines() if "ERROR" in ln]
    assert len(lines) == 1, processes.log("learner")
    # either sign of the second controller, whichever discovery showed first: its node name or
    # its command publisher
    where = f"in ROS_DOMAIN_ID={ros_env['ROS_DOMAIN_ID']}, namespace /"
    assert (f"2 nodes named /motor_program {where}" in lines[0]
            or ("2 command publishers on /effort_controller/commands" in lines[0]
                and where in lines[0])), lines[0]
    assert "--namespace" in lines[0] and "ROS_DOMAIN_ID" in lines[0]
    assert not RunFolder(tmp_path / "out", 0).records()
    # A second simulator sees the first one and does not start.
    processes.start("simulator2", node_cmd("weightlift_ros.nodes.simulator",
                                                  "--params-file", cfg))
    assert processes.exit_code("simulator2", 60) == 5, processes.log("simulator2")
    assert "not starting: 2 nodes named /arm_simulator" in processes.log("simulator2")
    assert sim.poll() is None           # the first one goes on
