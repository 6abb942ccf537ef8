"""The controller node (``motor_program``) as a real process, fed samples by this test's rclpy
node playing the driver: its defaults are the imitation program, it answers each distinct sample
stamp exactly once with MotorProgram.command(seconds(stamp - t0), q, qd) from the first sample
after ~/start_trial, stops on ~/stop, and validates its policy parameters (a rejected set keeps the
old policy)."""

from __future__ import annotations

import time
from collections.abc import Iterator

import numpy as np
import pytest

from test.ros_graph_client import GraphClient
from test.support.procs import Processes
from test.support.programs import imitation
from weightlift_ros.model.units import seconds
from weightlift_ros.model.world import World
from weightlift_ros.nodes.controller import POLICY_PARAMS
from weightlift_ros.policy.imitation import ImitationPolicy
from weightlift_ros.policy.motor_program import MotorProgram
from weightlift_ros.rosio import cdr, contract

pytestmark = [pytest.mark.ros]

WORLD = World.load()
PROGRAM = imitation()
NODE = "motor_program"
RNG = np.random.default_rng(0)


@pytest.fixture(scope="module")
def controller_node(module_graph: tuple[int, Processes]) -> Iterator[GraphClient]:
    """One controller process for the module's tests."""
    domain, processes = module_graph
    processes.start_module("controller", "weightlift_ros.nodes.controller")
    client = GraphClient(domain)
    client.wait_for(lambda: client.js_pub.get_subscription_count() > 0
                    and client.subs[3].get_publisher_count() > 0, 30, "the controller")
    client.started_with = client.get_params(NODE, POLICY_PARAMS)   # before any test set them
    yield client
    client.close()


@pytest.fixture
def controller(controller_node: GraphClient) -> GraphClient:
    """The module's controller as a fresh one: disarmed, the default program set again, nothing
    received yet."""
    c = controller_node
    assert c.trigger("/motor_program/stop").success
    ok, reason = c.set_params_atomically(NODE, PROGRAM.to_fields())
    assert ok, reason
    c.clear()
    return c


def expected(program: MotorProgram, t0: int, stamp: int, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    out = np.zeros(3)
    program.command(seconds(stamp - t0), np.array(q), np.array(qd), out)
    return out


def quiet(c: GraphClient, n: int, wait: float = 0.3) -> None:
    """No further command arrives (beyond ``n``) within ``wait`` s."""
    time.sleep(wait)
    assert len(c.commands()) == n


def test_defaults_are_the_imitation_program(controller: GraphClient) -> None:
    got = controller.started_with
    want = PROGRAM.to_fields()
    assert got.keys() == want.keys()
    for k in want:
        np.testing.assert_array_equal(np.array(got[k], dtype=float), np.array(want[k]), err_msg=k)


def test_each_sample_stamp_is_answered_once_from_the_first_sample_after_start(
        controller: GraphClient) -> None:
    c = controller
    q0, qd0 = RNG.normal(size=3), RNG.normal(size=3)
    c.send_sample(5_000_000_000, q0, qd0)
    quiet(c, 0)                                     # not armed: nothing
    assert c.trigger("/motor_program/start_trial").success
    t0 = 7_000_000_000
    sent = [(t0, q0, qd0), (t0, q0 + 1, qd0),                 # the same stamp again: ignored
            (t0 + 1_000_000, q0 * 0.5, qd0 * 2), (t0 - 5_000_000, q0, qd0),  # older: ignored
            (t0 + 2_000_000, -q0, qd0), (t0 + 1_500_000_000, q0 / 3, -qd0)]
    answered = [0, 2, 4, 5]
    for i, (stamp, q, qd) in enumerate(sent):
        c.send_sample(stamp, q, qd)
        if i in answered:
            n = answered.index(i) + 1
            c.wait_for(lambda: len(c.commands()) == n, 5, f"command {n}")  # noqa: B023 - used at once
        else:
            quiet(c, len(c.commands()), 0.15)
    quiet(c, len(answered))
    for cmd, i in zip(c.commands(), answered, strict=True):
        stamp, q, qd = sent[i]
        np.testing.assert_array_equal(cmd, expected(PROGRAM, t0, stamp, q, qd))
    assert [cdr.read_header_stamp(b) for _, b in c.raw(contract.TRIAL_START)] == [t0]
    # A driver listing its joints in another order is read by name.
    c.send_sample(t0 + 1_600_000_000, q0[[2, 0, 1]], qd0[[2, 0, 1]], names=("wrist", "shoulder", "elbow"))
    c.wait_for(lambda: len(c.commands()) == 5, 5, "command 5")
    np.testing.assert_array_equal(c.commands()[-1], expected(PROGRAM, t0, t0 + 1_600_000_000, q0, qd0))
    res = c.trigger("/motor_program/stop")
    assert res.success and res.message == f"stopped: answered 5 samples since t0_ns={t0}"
    c.send_sample(t0 + 4_000_000, q0, qd0)
    quiet(c, 5)
    # Re-armed: the next sample is the new t = 0, whatever its stamp.
    assert c.trigger("/motor_program/start_trial").success
    c.send_sample(t0 + 4_000_000, q0, qd0)
    c.wait_for(lambda: len(c.commands()) == 6, 5, "command 6")
    np.testing.assert_array_equal(c.commands()[-1], expected(PROGRAM, 0, 0, q0, qd0))
    c.wait_for(lambda: len(c.raw(contract.TRIAL_START)) == 2, 5, "the second trial_start")
    assert cdr.read_header_stamp(c.raw(contract.TRIAL_START)[-1][1]) == t0 + 4_000_000


def test_start_imitation_switches_on_convergence_and_stop_names_the_switch_times(
        controller: GraphClient) -> None:
    """~/start_imitation: PD to the via point, then the goal, W = I, switching at the first sample
    within the convergence threshold; ~/stop answers the times; ~/start_trial runs the program."""
    c = controller
    # A policy unlike the world's: the imitation takes its targets, kp, kv and torque limit,
    # and not its gains or switch times.
    policy = MotorProgram.initial(WORLD, [0.3, 0.6], [[-2.0, -1.5, -1.0]]).replace_arrays(
        targets=np.array([[-2.0, -1.5, -1.0], PROGRAM.goal + 0.1]), gains=PROGRAM.gains * 1.5,
        kp=600.0, kv=150.0, torque_limit=40.0)
    ok, reason = c.set_params_atomically(NODE, policy.to_fields())
    assert ok, reason
    via, goal = policy.via_points[0], policy.goal
    pd = ImitationPolicy.of(WORLD, policy)      # the core's policy, fed the same samples
    near = 0.5 * WORLD.program.convergence_threshold
    t0 = 3_000_000_000
    sent = [(t0, np.zeros(3)), (t0 + 400_000_000, via + 3 * near),     # not yet converged
            (t0 + 1_000_000_000, via + near),                           # converged: t*_1 = 1 s
            (t0 + 1_500_000_000, via), (t0 + 2_250_000_000, goal - near)]  # t*_2 = 2.25 s
    assert c.trigger("/motor_program/start_imitation").success
    qds = RNG.normal(size=(len(sent), 3))
    for i, ((stamp, q), qd) in enumerate(zip(sent, qds, strict=True)):
        c.send_sample(stamp, q, qd)
        c.wait_for(lambda: len(c.commands()) == i + 1, 5, f"command {i + 1}")  # noqa: B023
        want = pd.command(seconds(stamp - t0), q, qd, np.zeros(3))
        np.testing.assert_array_equal(c.commands()[-1], want)
    assert pd.switch_times == [1.0, 2.25]
    # the last command pulls to the goal with W = I (the program's gains are not used)
    np.testing.assert_allclose(c.commands()[-1], np.clip(600.0 * near - 150.0 * qds[-1], -40.0, 40.0),
                               rtol=0, atol=1e-12)
    res = c.trigger("/motor_program/stop")
    assert res.success
    assert res.message == f"stopped: answered 5 samples since t0_ns={t0}; switch_times=[1.0, 2.25]"
    assert "switch_times" not in c.trigger("/motor_program/stop").message     # said once
    # Back to the motor program on the next ~/start_trial; its stop answer names no switch times.
    assert c.trigger("/motor_program/start_trial").success
    q, qd = RNG.normal(size=3) * 0.01 + via, RNG.normal(size=3) * 0.01    # unsaturated torques
    c.send_sample(t0 + 5_000_000_000, q, qd)
    c.wait_for(lambda: len(c.commands()) == 6, 5, "command 6")
    np.testing.assert_array_equal(c.commands()[-1], expected(policy, 0, 0, q, qd))
    assert not np.allclose(c.commands()[-1], ImitationPolicy.of(WORLD, policy).command(
        0.0, q, qd, np.zeros(3)))
    assert "switch_times" not in c.trigger("/motor_program/stop").message


def test_policy_parameters_are_validated_and_a_rejected_set_keeps_the_old_policy(
        controller: GraphClient) -> None:
    c = controller
    bad: list[tuple[dict[str, object], list[str]]] = [
        ({"gains": [1.0] * 9}, ["gains", "18"]),                               # N = 1 needs 18
        ({"via_points": [0.0, 7.0, 0.0]}, ["via_points", "7.0", "6.28319"]),    # beyond 2 pi
        ({"via_points": [0.0] * 6}, ["gains", "27", "atomically"]),            # N changes alone
        ({"switch_times": [0.5, -1.0]}, ["switch_times", "[0, 10]"]),
        ({"goal": [0.0, 0.0]}, ["goal", "3"]),
        ({"gains": [float("nan")] * 18}, ["gains"]),
        ({"kp": -1.0}, ["kp"]),                                                # rclpy's range
        ({"torque_limit": 1e6}, ["torque_limit"]),
    ]
    for values, words in bad:
        [(ok, reason)] = c.set_params(NODE, values)
        assert not ok, values
        assert all(w in reason for w in words), (values, reason)
    ok, reason = c.set_params_atomically(NODE, {"via_points": [0.0] * 6, "gains": [1.0] * 18})
    assert not ok and "switch_times" in reason
    # Nothing changed: the controller still runs the imitation program.
    assert c.trigger("/motor_program/start_trial").success
    # Near the imitation program's via point: its PD1 torque is not saturated, so the new
    # program's commands below cannot equal the old one's by both saturating.
    q, qd = PROGRAM.via_points[0] + 0.01, np.full(3, 0.01)
    c.send_sample(1_000_000, q, qd)
    c.wait_for(lambda: len(c.commands()) == 1, 5, "command 1")
    np.testing.assert_array_equal(c.commands()[0], expected(PROGRAM, 0, 0, q, qd))
    # A consistent set for N = 2 via points, atomically: the next sample uses it.
    new = MotorProgram.initial(WORLD, [0.4, 0.9, 1.6], [[-1.0, -0.5, 0.2], [-2.0, -1.0, -0.5]])
    new = new.replace_arrays(gains=new.gains * 1.5, kp=800.0)
    ok, reason = c.set_params_atomically(NODE, new.to_fields())
    assert ok, reason
    got = c.get_params(NODE, ["via_points", "switch_times", "kp"])
    assert len(got["via_points"]) == 6 and list(got["switch_times"]) == [0.4, 0.9, 1.6]
    for stamp in (500_000_000, 1_000_000_000):
        c.send_sample(1_000_000 + stamp, q, qd)
    c.wait_for(lambda: len(c.commands()) == 3, 5, "commands 2 and 3")
    for cmd, stamp in zip(c.commands()[1:], (500_000_000, 1_000_000_000), strict=True):
        np.testing.assert_array_equal(cmd, expected(new, 0, stamp, q, qd))
        assert not np.array_equal(cmd, expected(PROGRAM, 0, stamp, q, qd))
