"""A lockstep trial through the real simulator and controller processes gives the same outcome,
cost and samples as the in-process core evaluation (trial.run_trial) of the same policy - to 1e-9
(in fact bit for bit): for the imitation program at 0 kg, at 1 kg where it hits the support
structure, and with sensor noise on - with the nodes' hot path in the DDS receive thread, on
the private rcl wait set and on its public-rclpy fallback. The trial is driven from this test's
rclpy node the way the learner drives it (reset, parameter services, start/stop) and judged from the recorded
/joint_states, /diagnostics and /motor_program/trial_start with task.judge_stream."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from test.ros_graph_client import GraphClient, run_graph_trial
from test.support.procs import Processes
from test.support.programs import imitation
from weightlift_ros.engine.trial import run_trial
from weightlift_ros.model.world import World
from weightlift_ros.nodes import hot
from weightlift_ros.sim.noise import SensorNoise

pytestmark = [pytest.mark.ros]

WORLD = World.load()
PROGRAM = imitation()


@pytest.fixture(params=[hot.DDS_THREAD, hot.WAIT_SET, hot.EXECUTOR],
                ids=["dds-thread", "wait-set", "public-rclpy"])
def graph(request: pytest.FixtureRequest, processes: Processes, ros_domain: int) -> Iterator[GraphClient]:
    """The graph with the nodes' hot path in the DDS receive thread (``WEIGHTLIFT_DDS_THREAD=1``),
    on the rcl wait set (the default), or forced onto the public-rclpy fallback (nodes/hot.py):
    each must give the in-process trial bit for bit."""
    processes.env[hot.PUBLIC_ENV] = "1" if request.param == hot.EXECUTOR else "0"
    processes.env[hot.DDS_THREAD_ENV] = "1" if request.param == hot.DDS_THREAD else "0"
    processes.start_module("simulator", "weightlift_ros.nodes.simulator",
                           "--ros-args", "-p", "mode:=lockstep")
    processes.start_module("controller", "weightlift_ros.nodes.controller")
    client = GraphClient(ros_domain)
    try:
        said = f"hot subscriptions: {request.param}"
        client.wait_for(lambda: all(said in processes.log(n) for n in ("simulator", "controller")),
                        30.0, f"the nodes to report their hot path {request.param}", 0.05)
        yield client
    finally:
        client.close()


# (payload kg, noise (q_std, qd_std, seed), expected outcome)
CASES = [
    (0.0, (0.0, 0.0, 0), "goal"),
    (1.0, (0.0, 0.0, 0), "contact:support_structure"),
    (0.0, (0.01, 0.05, 7), "goal"),
]


def test_lockstep_trials_equal_the_in_process_trials(graph: GraphClient, processes: Processes) -> None:
    dt = WORLD.arm.dt_ns
    for payload, noise, expected in CASES:
        case = f"{payload} kg, noise {noise}"
        result, stream = run_graph_trial(graph, WORLD.task, payload, PROGRAM.to_fields(), noise)
        sensor = SensorNoise(*noise) if noise[0] or noise[1] else None
        ref = run_trial(WORLD, PROGRAM, payload, sensor, record=True)
        assert ref.trajectory is not None
        assert ref.result.outcome == expected, case
        assert result.outcome == ref.result.outcome, (case, processes.log("simulator")[-2000:])
        assert abs(result.cost - ref.result.cost) <= 1e-9, (case, result, ref.result)
        assert abs(result.effort - ref.result.effort) <= 1e-9, case
        assert abs(result.duration - ref.result.duration) <= 1e-9, case
        assert result.steps == ref.result.steps, case
        # Every sample of the trial arrived, once, dt apart, and equals the in-process one.
        n = ref.result.steps + 1
        assert stream.stamps.size >= n, case
        assert np.all(np.diff(stream.stamps[:n]) == dt), case
        np.testing.assert_array_equal(stream.q[:n], ref.trajectory.q, err_msg=case)
        np.testing.assert_array_equal(stream.qd[:n], ref.trajectory.qd, err_msg=case)
        np.testing.assert_array_equal(stream.effort[:n], ref.trajectory.tau, err_msg=case)
        if expected.startswith("contact"):
            t0 = stream.t0_ns
            assert t0 is not None
            assert next(e for e in stream.events if e[0] >= t0) == (stream.stamps[n - 1], expected), case
