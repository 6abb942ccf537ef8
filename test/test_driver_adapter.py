"""A bare arm made whole: the simulator with ``bare: true`` (node ``bare_arm``: only
``/joint_states`` and ``/effort_controller/commands``) plus ``driver_adapter`` (node
``arm_simulator``), real processes. The adapter's ~/reset homes the arm, its events are the
simulator's own (same steps, same event, same stamp), the payload goes through the bare arm's
parameter, a reset that cannot home fails with why - or, beside a simulator standing in for the
operator, has the arm put back at the start by it and homes from there; the real controller and
learner run over it, and every trial equals the in-process trial started from the homed state the
bag recorded."""

from __future__ import annotations

import json
import sys
from collections.abc import Generator, Iterator
from pathlib import Path

import numpy as np
import pytest

from test.ros_graph_client import GraphClient, run_graph_trial
from test.support.driver import DT, newest, step
from test.support.procs import Processes
from weightlift_ros.app.graph_report import placements
from weightlift_ros.model.world import World
from weightlift_ros.rosio import contract

pytestmark = [pytest.mark.ros]

WORLD = World.load()
START = np.array(WORLD.task.start)
# A reset homes the arm: a few thousand lockstep round trips: a bound for a loaded machine, not
# a speed
HOMING_WAIT = 300.0
TOL = 0.001        # config/nodes.yaml driver_adapter.homing_position_tolerance


def start_bare(processes: Processes, mode: str, operator_node: str = contract.BARE_ARM_NODE,
               *adapter: str) -> None:
    processes.start_module("bare_arm", "weightlift_ros.nodes.simulator", "--ros-args",
                           "-r", f"__node:={contract.BARE_ARM_NODE}", "-p", f"mode:={mode}",
                           "-p", f"{contract.BARE}:=true")
    processes.start_module("adapter", "weightlift_ros.nodes.driver_adapter", "--ros-args",
                           "-p", f"mode:={mode}",
                           # config/nodes.yaml's "" (a real arm) unless a node stands in
                           *(["-p", f"{contract.OPERATOR_NODE}:={operator_node}"]
                             if operator_node else []),
                           *[a for p in adapter for a in ("-p", p)])


def bare_client(processes: Processes, ros_domain: int, mode: str,
                publishers: bool = True) -> Generator[GraphClient, None, None]:
    start_bare(processes, mode)
    client = GraphClient(ros_domain, publishers=publishers)
    client.wait_for(lambda: client.raw(contract.JOINT_STATES), 30, "the first sample")
    yield client
    client.close()


@pytest.fixture
def bare_lockstep(processes: Processes, ros_domain: int) -> Iterator[GraphClient]:
    yield from bare_client(processes, ros_domain, "lockstep")


@pytest.fixture
def bare_realtime(processes: Processes, ros_domain: int) -> Iterator[GraphClient]:
    yield from bare_client(processes, ros_domain, "realtime")


def topics_of(c: GraphClient, node: str) -> set[str]:
    """What ``node`` publishes or subscribes, but what every (lifecycle) node has."""
    pubs = {n for n, _ in c.node.get_publisher_names_and_types_by_node(node, "/")}
    subs = {n for n, _ in c.node.get_subscriber_names_and_types_by_node(node, "/")}
    return (pubs | subs) - {"/rosout", "/parameter_events", f"/{node}/transition_event"}


def test_reset_homes_events_are_the_simulators_and_payload_goes_through(
        bare_lockstep: GraphClient, processes: Processes) -> None:
    from weightlift_ros.sim.plant import Plant

    c = bare_lockstep
    c.wait_for(lambda: (contract.BARE_ARM_NODE, "/") in c.node.get_node_names_and_namespaces()
               and contract.COMMANDS in topics_of(c, contract.BARE_ARM_NODE), 30, "the bare arm")
    # The bare arm offers the two ros2_control topics, and nothing else of the contract.
    assert topics_of(c, contract.BARE_ARM_NODE) == {contract.JOINT_STATES, contract.COMMANDS}
    services = {n for n, _ in c.node.get_service_names_and_types_by_node(contract.BARE_ARM_NODE,
                                                                         "/")}
    assert contract.node_name(contract.BARE_ARM_NODE, contract.RESET_SERVICE) not in services
    # but for the operator's hands that a simulator lends its adapter
    assert contract.node_name(contract.BARE_ARM_NODE, contract.PLACE_AT_START_SERVICE) in services

    t0 = c.reset(HOMING_WAIT)
    # Drive the elbow into its limit, as a controller would; the adapter judges the samples.
    commands = [[0.0, 50.0, 0.0]] * 1500
    stamp = t0
    for u in commands:
        stamp = step(c, u, stamp)[0]
        if c.events():
            break
    [(event_stamp, event)] = c.wait_for(lambda: c.events(), 10, "the adapter's event")
    plant = Plant(WORLD, 0.0)
    k = next(k for k, u in enumerate(commands, 1) if plant.apply(np.array(u)) is not None)
    assert (event, event_stamp) == (plant.stop_event, t0 + k * DT)
    assert event == "joint_limit"

    # Reset: the payload is mounted through the bare arm's parameter, then the arm is homed.
    assert c.set_params(contract.DRIVER_NODE, {"payload_mass": 0.5}) == [(True, "")]
    t1 = c.reset(HOMING_WAIT)
    assert c.get_params(contract.BARE_ARM_NODE, ["payload_mass"]) == {"payload_mass": 0.5}
    assert c.get_params(contract.DRIVER_NODE, ["mounted_payload"]) == {"mounted_payload": 0.5}
    s, q, qd, _ = newest(c)
    assert s == t1 > stamp
    assert np.max(np.abs(q - START)) <= TOL and np.max(np.abs(qd)) <= 0.01
    # t0 is re-published until the arm steps past it; the next command steps it.
    n = len([b for _, b in c.raw(contract.JOINT_STATES)])
    c.wait_for(lambda: len(c.raw(contract.JOINT_STATES)) >= n + 3, 10, "t0 re-published")
    assert newest(c)[0] == t1
    assert step(c, [0.0, 0.0, 0.0], t1)[0] == t1 + DT

    # A homing move that cannot finish (0.2 s: from a posture at rest at the start it does):
    # the simulator standing in for the operator puts the arm at the start, and it homes there.
    # The drive folds the arm clear of everything (in-process: 0.36 m clear at the time-out),
    # where the straight jump to the start passes through the support structure.
    stamp, before = t1, len(c.events())
    for u in [[25.0, 25.0, 25.0]] * 350:
        stamp = step(c, u, stamp)[0]
    assert np.max(np.abs(newest(c)[1] - START)) > 0.5
    assert c.set_params(contract.DRIVER_NODE, {"homing_timeout": 0.2}) == [(True, "")]
    t2 = c.reset(HOMING_WAIT)
    s, q, qd, _ = newest(c)
    assert s == t2 > stamp
    assert np.max(np.abs(q - START)) <= TOL and np.max(np.abs(qd)) <= 0.01
    c.wait_for(lambda: "operator: homing did not hold the start posture within 0.2 s"
               in processes.log("adapter"), 10, "the adapter's warning")
    # as weightlift graph counts it in its summary
    assert placements(processes.log("adapter").splitlines()) == 1
    # the jump to the start was no motion: not judged (no contact:support_structure), and the
    # next trial's events are
    assert c.set_params(contract.DRIVER_NODE, {"homing_timeout": 30.0}) == [(True, "")]
    stamp = t2
    for u in commands:
        stamp = step(c, u, stamp)[0]
        if len(c.events()) > before:
            break
    new = c.wait_for(lambda: c.events()[before:], 10, "the adapter's event")
    assert [e for _, e in new] == ["joint_limit"] and new[0][0] > t2
    assert processes.procs[1][1].poll() is None, processes.log("adapter")


def test_a_real_arm_asks_an_operator_for_the_payload(processes: Processes,
                                                     ros_domain: int) -> None:
    start_bare(processes, "lockstep", "")
    c = GraphClient(ros_domain)
    try:
        c.wait_for(lambda: c.raw(contract.JOINT_STATES), 30, "the first sample")
        assert c.set_params(contract.DRIVER_NODE, {"payload_mass": 1.5}) == [(True, "")]
        res = c.trigger(contract.RESET, HOMING_WAIT)
        assert not res.success
        assert "an operator must mount it" in res.message and "mounted_payload:=1.5" in res.message
        # the status goes out on /diagnostics beside the service's answer: it may come after it
        warn = c.wait_for(lambda: [s for s in c.statuses(contract.DRIVER_STATUS)
                                   if s["_message"].startswith("operator")], 10, "the operator's status")
        assert warn[-1]["payload_mass"] == "1.5"
        # The operator mounts it (here: the bare arm's parameter) and says so.
        assert c.set_params(contract.BARE_ARM_NODE, {"payload_mass": 1.5}) == [(True, "")]
        assert c.set_params(contract.DRIVER_NODE, {"mounted_payload": 1.5}) == [(True, "")]
        stamp = c.reset(HOMING_WAIT)
        assert c.get_params(contract.BARE_ARM_NODE, ["payload_mass"]) == {"payload_mass": 1.5}
        # A homing move that cannot finish answers success = false, saying why; nobody here
        # stands in for the operator
        for u in [[50.0, 50.0, 50.0]] * 200:
            stamp = step(c, u, stamp)[0]
        assert c.set_params(contract.DRIVER_NODE, {"homing_timeout": 0.2}) == [(True, "")]
        res = c.trigger(contract.RESET, HOMING_WAIT)
        assert not res.success
        assert "homing did not hold the start posture within 0.2 s" in res.message
    finally:
        c.close()


def test_controller_trial_over_the_bare_arm_equals_the_in_process_trial_from_the_homed_state(
        bare_lockstep: GraphClient, processes: Processes) -> None:
    from weightlift_ros.engine.imitation import imitation_program
    from weightlift_ros.engine.trial import run_trial

    processes.start_module("controller", "weightlift_ros.nodes.controller")
    c = bare_lockstep
    program = imitation_program(WORLD)
    for payload in (0.0, 0.25):
        for _ in range(3):
            # This process can fall more than the writer's 1000 samples behind on a loaded
            # machine (then the stream has a hole): run the trial again, as the learner does.
            result, stream = run_graph_trial(c, WORLD.task, payload, None)
            if np.all(np.diff(stream.stamps[:result.steps + 1]) == DT):
                break
        assert np.all(np.diff(stream.stamps[:result.steps + 1]) == DT), "samples lost 3 times"
        start = (stream.q[0].copy(), stream.qd[0].copy())    # noise-free: the true state
        ref = run_trial(WORLD, program, payload, start=start).result
        assert result.outcome == ref.outcome == "goal"
        assert result.cost == ref.cost and result.steps == ref.steps
    # The first trial started exactly at the start (the arm had not moved): the full driver's.
    assert run_trial(WORLD, program, 0.0).result.outcome == "goal"


LEARNER_SCHEDULE = """\
learner:
  ros__parameters:
    seed: 5
    service_timeout: 300.0         # a reset over the bare arm homes it first (HOMING_WAIT)
    schedule:
      payload_start: 0.0
      payload_step: 0.25
      max_payload: 0.25
      timing_trials: 2
      pd_trials: 1
"""


def homed_start(folder: Path, trial: int) -> tuple[np.ndarray, np.ndarray]:
    """The true state at the trial's t0 (no sensor noise), from the trial's bag."""
    from weightlift_ros.rosio.bag_reader import Bag
    from weightlift_ros.rosio.contract import JUDGED
    from weightlift_ros.rosio.stream import TrialStream

    stream = TrialStream.from_messages(Bag.open(folder / "bags" / f"trial_{trial:05d}")
                                       .messages(JUDGED))
    stamps, q, qd, _ = stream.arrays()
    assert stream.t0_ns is not None
    i = int(np.searchsorted(stamps, stream.t0_ns))
    assert stamps[i] == stream.t0_ns
    return q[i], qd[i]


def test_a_realtime_bare_arm_homes_after_a_trial(bare_realtime: GraphClient,
                                                 processes: Processes) -> None:
    """Realtime: the arm steps at 1 kHz whatever comes, so each homing command lags the sample it
    answers by a step or more (the law tolerates it: sim/homing.py). A reset homes the arm at
    rest, a controller trial moves it, and the next reset homes it from wherever the trial left
    it. Outcomes in realtime depend on the machine's load: not asserted."""
    c = bare_realtime
    processes.start_module("controller", "weightlift_ros.nodes.controller")
    c.wait_for(lambda: c.node.count_subscribers(contract.JOINT_STATES) >= 3, 30,
               "the controller's subscription")
    for _ in range(2):
        assert c.trigger("/motor_program/stop").success
        c.reset(HOMING_WAIT)
        _, q, qd, _ = newest(c)
        assert np.max(np.abs(q - START)) <= 10 * TOL and np.max(np.abs(qd)) <= 0.1, (q, qd)
        # the reset's status goes out on /diagnostics beside the service's answer: it may come
        # after it
        done = c.wait_for(lambda: c.statuses(contract.RESET_STATUS), 10, "the reset's status")
        assert done and int(done[-1]["homing_steps"]) >= 0
        c.clear()
        assert c.trigger("/motor_program/start_trial").success
        c.wait_for(lambda: c.judge(WORLD.task), 60, "the trial to be decided", 0.05)
    assert c.trigger("/motor_program/stop").success
    c.reset(HOMING_WAIT)
    assert all(p.poll() is None for _, p, _ in processes.procs), processes.log("adapter")


@pytest.mark.timeout(900)   # its graph's own budget: homing between trials
@pytest.mark.parametrize("driver", ["core", "mujoco"])
def test_graph_bare_equals_in_process_from_the_homed_starts(ros_env: dict[str, str],
                                                            tmp_path: Path, driver: str) -> None:
    """``weightlift graph --bare [--driver mujoco]``: the driver as a bare arm, made whole by the
    adapter; every SRS trial equals the in-process trial of the same program on the same physics
    (MuJoCo's judged as the adapter judges it) from the state the bag recorded at t0, and every
    bag agrees with the live run."""
    import os
    import subprocess

    from test.support.procs import REPO
    from weightlift_ros.app.bagtools import evaluate
    from weightlift_ros.engine.trial import run_trial
    from weightlift_ros.mjsim.plant import AdaptedMujocoPlant
    from weightlift_ros.policy.motor_program import MotorProgram
    from weightlift_ros.run.records import RunFolder
    from weightlift_ros.sim.plant import Plant

    twin = AdaptedMujocoPlant if driver == "mujoco" else Plant

    schedule = tmp_path / "schedule.yaml"
    # 2 timing trials (the program and one perturbation) + 1 PD trial a payload: every trial is
    # checked alone, so a longer run adds homing moves, not assertions. Both arms cross a
    # payload: the adapter passes the new one to the bare arm, and MuJoCo's arm has it in its
    # compiled model (it once kept the first one after the learner's change, and the reset then
    # never homed).
    payloads = [0.0, 0.25]
    schedule.write_text(LEARNER_SCHEDULE)
    out = tmp_path / "bags"
    env = {**ros_env, "PYTHONPATH": os.pathsep.join([str(REPO), ros_env.get("PYTHONPATH", "")])}
    r = subprocess.run([sys.executable, "-m", "weightlift_ros.app.cli", "graph", "--bare",
                        "--driver", driver, "--schedule", str(schedule), "--out", str(out),
                        "--check", "2", "--no-plots", "--json"],
                       env=env, capture_output=True, text=True, timeout=900, cwd=tmp_path)
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-2000:]
    # every end of this schedule homes: none needed the operator's stand-in
    assert "]: operator: " not in r.stdout, r.stdout[-4000:]
    info = json.loads(r.stdout.strip().splitlines()[-1])
    assert info["operator_placements"] == 0
    assert info["finished"] is True and info["trials"] == 3 * len(payloads)
    assert all(c["agrees"] for c in info["checks"])
    folder = RunFolder(out, 0)
    assert sorted({rec.payload for rec in folder.records()}) == payloads
    for rec in folder.records():
        assert evaluate(folder.bag_path(rec.trial), WORLD.task)["agrees"] is True, rec.trial
        assert rec.lost_messages == 0
        q0, qd0 = homed_start(folder.path, rec.trial)
        assert np.max(np.abs(q0 - START)) <= TOL and np.max(np.abs(qd0)) <= 0.01
        program = MotorProgram.from_json(rec.program)
        ref = run_trial(WORLD, program, rec.payload, start=(q0, qd0), plant_factory=twin).result
        assert (rec.outcome, rec.steps, rec.cost) == (ref.outcome, ref.steps, ref.cost), rec.trial
