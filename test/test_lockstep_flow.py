"""Lockstep loses nothing (issue 10): the driver keeps the graph within ``contract.FLOW_WINDOW``
steps of what the learner's recorder acknowledged, so a learner frozen mid-trial (SIGSTOP: its DDS
threads stop too, as under a starved CPU) loses no message - without the flow control the driver
runs thousands of steps past the writers' 1000-sample history and the trial has a hole. A learner
frozen for longer than the driver waits for it loses messages, and that trial is never recorded:
with no retries left the run stops with one line saying so."""

from __future__ import annotations

import signal
import subprocess
import time
from pathlib import Path

import pytest

from test.ros_graph_client import GraphClient
from test.support.graph import (
    GRAPH_CONFIG,
    ONE_PAYLOAD,
    ONE_PAYLOAD_TRIALS,
    TINY,
    check_run,
    n_records,
    node_cmd,
    wait_for,
)
from test.support.procs import Processes
from weightlift_ros.driver.core import RECORDER_TIMEOUT_NS
from weightlift_ros.rosio import contract
from weightlift_ros.run.records import RunFolder

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def _start_graph(processes: Processes, tmp_path: Path, schedule_text: str
                 ) -> tuple[subprocess.Popen[bytes], RunFolder]:
    schedule = tmp_path / "schedule.yaml"
    schedule.write_text(schedule_text)
    out = tmp_path / "bags"
    cfg = str(GRAPH_CONFIG)
    processes.start("simulator", node_cmd("weightlift_ros.nodes.simulator", "--params-file", cfg))
    processes.start("controller", node_cmd("weightlift_ros.nodes.controller", "--params-file", cfg))
    # No retries: one trial with a lost message fails the run.
    mine = tmp_path / "learner.yaml"
    mine.write_text(f"learner:\n  ros__parameters:\n    output_dir: {out}\n    trial_retries: 0\n")
    learner = processes.start("learner", node_cmd(
        "weightlift_ros.nodes.learner", "--params-file", cfg, "--params-file", str(schedule),
        "--params-file", str(mine)))
    return learner, RunFolder(out, 0)


def _steps(graph: GraphClient) -> int:
    return len(graph.raw(contract.JOINT_STATES))


def _freeze_mid_trial(learner: subprocess.Popen[bytes], graph: GraphClient, seconds: float) -> None:
    """SIGSTOP the learner while the driver is stepping (samples arriving), for ``seconds``."""
    before = _steps(graph)
    wait_for(lambda: _steps(graph) > before + 200, 60, "the driver stepping a trial")
    learner.send_signal(signal.SIGSTOP)
    try:
        time.sleep(seconds)
    finally:
        learner.send_signal(signal.SIGCONT)


def _freeze_past_the_timeout(learner: subprocess.Popen[bytes], graph: GraphClient) -> None:
    """SIGSTOP the learner mid-trial past the driver's wait for its recorder, and until the driver
    has gone on by more samples than the writer keeps for it (then the trial has lost some, on
    any machine's speed) or has ended the trial first (samples stop: no loss this time)."""
    before = _steps(graph)
    wait_for(lambda: _steps(graph) > before + 200, 60, "the driver stepping a trial")
    learner.send_signal(signal.SIGSTOP)
    try:
        lost_beyond = _steps(graph) + contract.FLOW_WINDOW + contract.TOPICS[contract.JOINT_STATES].depth
        time.sleep(RECORDER_TIMEOUT_NS * 1e-9)
        deadline = time.monotonic() + 120.0      # only a bound for a broken driver
        seen, moved = _steps(graph), time.monotonic()
        while _steps(graph) <= lost_beyond + 50 and time.monotonic() < deadline:
            if _steps(graph) != seen:
                seen, moved = _steps(graph), time.monotonic()
            elif time.monotonic() - moved > 3.0:
                break                            # the trial ended before a loss
            time.sleep(0.05)
    finally:
        learner.send_signal(signal.SIGCONT)


def _recorder_waits(graph: GraphClient) -> int:
    status = graph.statuses()
    return int(status[-1]["recorder_waits"]) if status else 0


def test_a_frozen_recorder_holds_the_lockstep_driver_and_loses_nothing(
        processes: Processes, ros_domain: int, tmp_path: Path) -> None:
    learner, folder = _start_graph(processes, tmp_path, ONE_PAYLOAD)
    graph = GraphClient(ros_domain, publishers=False)
    try:
        wait_for(lambda: n_records(folder) >= 1, 180, "the first trial", processes)
        # Freeze until the driver was seen holding a command for the recorder (a freeze can
        # fall between two trials, when the driver is idle anyway), at most 10 times.
        for _ in range(10):
            _freeze_mid_trial(learner, graph, 1.5)
            seen = len(graph.statuses())
            wait_for(lambda seen=seen: len(graph.statuses()) >= seen + 2, 10, "a status after it")
            if _recorder_waits(graph) > 0:
                break
        assert _recorder_waits(graph) > 0, processes.log("simulator")[-3000:]
        assert int(graph.statuses()[-1]["recorder_timeouts"]) == 0
        wait_for(lambda: learner.poll() is not None, 300, "the learner to finish", processes)
    finally:
        graph.close()
    assert learner.returncode == 0, processes.log("learner")[-3000:]
    assert "lost in transport" not in processes.log("learner")
    # lost_messages 0, equal to the in-process run
    check_run(folder, tmp_path / "schedule.yaml", ONE_PAYLOAD_TRIALS)


def test_a_recorder_frozen_past_the_timeout_fails_the_run_in_one_line(
        processes: Processes, ros_domain: int, tmp_path: Path) -> None:
    # TINY: up to ten freezes may be needed before one falls mid-trial, and the run must last
    learner, folder = _start_graph(processes, tmp_path, TINY)
    graph = GraphClient(ros_domain, publishers=False)
    try:
        wait_for(lambda: n_records(folder) >= 1, 180, "the first trial", processes)
        for _ in range(10):
            done = n_records(folder)
            _freeze_past_the_timeout(learner, graph)
            wait_for(lambda done=done: learner.poll() is not None or n_records(folder) > done + 1, 120,
                     "the learner to fail or go on", processes)
            if learner.poll() is not None:
                break
        wait_for(lambda: learner.poll() is not None, 60, "the learner to stop", processes)
    finally:
        graph.close()
    log = processes.log("learner")
    assert learner.returncode == 1, log[-3000:]
    errors = [line for line in log.splitlines() if "messages lost in transport" in line]
    assert len(errors) == 1 and "recorded only whole" in errors[0], log[-3000:]
    assert "not waiting for it this trial" in processes.log("simulator")
    # no trial was recorded with a loss
    assert all(r.lost_messages == 0 for r in folder.records())
