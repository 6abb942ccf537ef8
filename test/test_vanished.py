"""A vanished node surfaces in seconds, by name (docs/running.md, "A node vanishes"), with real
processes: the driver SIGKILLed mid-run is named by the learner from its liveliness lapsing - not
by a service time-out - and, restarted, lets the run carry on to records equal to the
uninterrupted (in-process) run; with ``vanished_wait: 0`` a SIGKILLed controller stops the
learner at once with one line naming it and exit code 3."""

from __future__ import annotations

from pathlib import Path

import pytest

from test.support.graph import (
    GRAPH_CONFIG,
    ONE_PAYLOAD,
    ONE_PAYLOAD_TRIALS,
    check_run,
    n_records,
    node_cmd,
    wait_for,
)
from test.support.procs import Processes
from weightlift_ros.run.records import RunFolder

pytestmark = [pytest.mark.ros, pytest.mark.slow]

TIMED_OUT = "no answer within"      # what a service time-out says (CallError)


def start(processes: Processes, tmp_path: Path, vanished_wait: float, suffix: str = ""
          ) -> tuple[RunFolder, Path]:
    cfg = str(GRAPH_CONFIG)
    schedule = tmp_path / "one_payload.yaml"
    schedule.write_text(ONE_PAYLOAD)
    out = tmp_path / "bags"
    mine = tmp_path / "learner.yaml"
    # a service time-out far beyond the liveliness lease: what surfaces first tells which one acted
    mine.write_text(f"learner:\n  ros__parameters:\n    output_dir: {out}\n    "
                    f"vanished_wait: {vanished_wait}\n    service_timeout: 60.0\n")
    processes.start("simulator", node_cmd("weightlift_ros.nodes.simulator", "--params-file", cfg))
    processes.start("controller", node_cmd("weightlift_ros.nodes.controller", "--params-file", cfg))
    processes.start("learner", node_cmd("weightlift_ros.nodes.learner", "--params-file", cfg,
                                        "--params-file", str(schedule), "--params-file", str(mine)))
    return RunFolder(out, 0), schedule


@pytest.mark.timeout(900)   # a graph run and a driver restart
def test_a_killed_driver_is_named_and_a_restarted_one_lets_the_run_go_on(
        processes: Processes, tmp_path: Path) -> None:
    folder, schedule = start(processes, tmp_path, vanished_wait=300.0)
    wait_for(lambda: n_records(folder) >= 3, 300, "3 finished trials", processes)
    sim = processes.procs[0][1]
    sim.kill()                                  # SIGKILL: no goodbye on the wire
    sim.wait(10)
    killed_at = n_records(folder)
    wait_for(lambda: "vanished" in processes.log("learner"), 120, "the learner to notice",
             processes)
    processes.start("simulator2", node_cmd("weightlift_ros.nodes.simulator", "--params-file",
                                           str(GRAPH_CONFIG)))
    learner = processes.procs[2][1]
    wait_for(lambda: learner.poll() is not None, 600, "the learner to finish", processes)
    log = processes.log("learner")
    assert learner.returncode == 0, log[-4000:]
    lines = log.splitlines()
    gone = [i for i, ln in enumerate(lines) if "the driver /arm_simulator vanished" in ln]
    assert gone, log[-4000:]
    assert "waiting up to 300 s for it to come back" in lines[gone[0]]
    assert TIMED_OUT not in log                 # named from its liveliness, not a time-out
    back = [i for i, ln in enumerate(lines) if "the graph is back" in ln]
    again = [i for i, ln in enumerate(lines) if "repeating trial" in ln]
    assert back and again and gone[0] < back[0] < again[0], log[-4000:]
    assert killed_at < ONE_PAYLOAD_TRIALS
    # the repeated trial is run from its reset on the new driver: the run equals the
    # uninterrupted one, record for record (lockstep: a trial depends only on what it is sent)
    check_run(folder, schedule, ONE_PAYLOAD_TRIALS)


def test_a_killed_controller_stops_the_learner_at_once_with_its_name(
        processes: Processes, tmp_path: Path) -> None:
    folder, _ = start(processes, tmp_path, vanished_wait=0.0)
    wait_for(lambda: n_records(folder) >= 1, 300, "a finished trial", processes)
    ctrl = processes.procs[1][1]
    ctrl.kill()
    ctrl.wait(10)
    # exit 3 and the name, not 1 and a time-out (the bound only keeps a broken test from hanging)
    assert processes.exit_code("learner", 300) == 3, processes.log("learner")[-4000:]
    log = processes.log("learner")
    errors = [ln for ln in log.splitlines() if "ERROR" in ln]
    assert len(errors) == 1, log[-4000:]
    assert "the controller /motor_program vanished (its liveliness lapsed" in errors[0]
    assert TIMED_OUT not in log
