"""The driver contract is enough: a minimal driver written here from docs/interfaces.md alone -
its own physics through dynamics.euler_step, no Plant, no simulator module - stands in for the
simulator, and the real controller (and the real learner, for one trial) complete trials against
it. Run as ``python -m test.test_driver_swap`` it is that driver."""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from test.support.procs import Processes
from weightlift_ros.model.world import World

pytestmark = [pytest.mark.ros]

WORLD = World.load()


# --- the minimal driver (docs/interfaces.md: topics, QoS, ~/reset, parameters, events, lockstep) --
def driver_main() -> int:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    from std_srvs.srv import Trigger

    from weightlift_ros.sim.dynamics import euler_step

    def qos(depth: int) -> QoSProfile:
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)

    arm = WORLD.arm
    dt_ns = arm.dt_ns

    class MinimalDriver(Node):
        """Lockstep: sample k out, one command in, one Euler step, sample k+1 out."""

        def __init__(self) -> None:
            super().__init__("arm_simulator")
            self.declare_parameter("payload_mass", 0.0)
            # Accepted and ignored, as the contract allows a real arm to.
            self.declare_parameter("noise_q_std", 0.0)
            self.declare_parameter("noise_qd_std", 0.0)
            self.declare_parameter("noise_seed", 0)
            self.js = self.create_publisher(JointState, "/joint_states", qos(1000))
            self.diag = self.create_publisher(DiagnosticArray, "/diagnostics", qos(100))
            self.create_subscription(Float64MultiArray, "/effort_controller/commands",
                                     self.on_command, qos(10))
            self.create_service(Trigger, "~/reset", self.on_reset)
            self.create_timer(0.005, self.republish)
            self.stamp = -dt_ns
            self.reset()

        def reset(self) -> int:
            self.q = np.array(WORLD.task.start, dtype=float)
            self.qd = np.zeros(3)
            self.effort = np.zeros(3)
            self.cmd = np.zeros(3)
            self.payload = float(self.get_parameter("payload_mass").value)
            self.stopped: str | None = None
            self.stamp += dt_ns
            self.awaiting = True
            self.publish()
            return self.stamp

        def on_reset(self, _req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
            res.success, res.message = True, f"t0_ns={self.reset()}"
            return res

        def publish(self) -> None:
            m = JointState(name=list(arm.joint_names), position=self.q.tolist(),
                           velocity=self.qd.tolist(), effort=self.effort.tolist())
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(self.stamp, 1_000_000_000)
            self.js.publish(m)

        def republish(self) -> None:
            if self.awaiting:
                self.publish()

        def on_command(self, msg: Float64MultiArray) -> None:
            data = list(msg.data)
            if len(data) == 3 and all(math.isfinite(x) for x in data):
                self.cmd = np.clip(np.array(data), -arm.torque_limit, arm.torque_limit)
            self.awaiting = False
            self.effort = np.zeros(3) if self.stopped else self.cmd.copy()
            self.q, self.qd = euler_step(self.q, self.qd, self.effort, self.payload, arm)
            self.stamp += dt_ns
            if self.stopped is None and max(abs(self.q[1]), abs(self.q[2])) > arm.joint_limit:
                self.stopped = "joint_limit"
                d = DiagnosticArray()
                d.header.stamp.sec, d.header.stamp.nanosec = divmod(self.stamp, 1_000_000_000)
                d.status = [DiagnosticStatus(
                    level=DiagnosticStatus.ERROR, name="arm_simulator: protective stop",
                    message="protective stop: joint_limit",
                    values=[KeyValue(key="event", value="joint_limit"),
                            KeyValue(key="stamp_ns", value=str(self.stamp))])]
                self.diag.publish(d)
            self.publish()

    rclpy.init()
    node = MinimalDriver()
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


# --- the tests ------------------------------------------------------------------------------
@pytest.fixture
def swapped(processes: Processes) -> Iterator[Processes]:
    processes.start_module("driver", "test.test_driver_swap")
    processes.start_module("controller", "weightlift_ros.nodes.controller")
    yield processes


def test_controller_completes_a_trial_against_a_driver_written_from_the_contract(
        swapped: Processes, ros_domain: int) -> None:
    from test.ros_graph_client import GraphClient, run_graph_trial
    from weightlift_ros.engine.imitation import imitation_program
    from weightlift_ros.engine.trial import run_trial

    program = imitation_program(WORLD)
    ref = run_trial(WORLD, program, 0.0).result
    client = GraphClient(ros_domain)
    try:
        # The controller's defaults (the imitation program) drive it; no policy is set.
        result, _ = run_graph_trial(client, WORLD.task, 0.0, None)
    finally:
        client.close()
    assert result.outcome == "goal", swapped.log("driver")[-2000:]
    # Same Euler arithmetic, and no contact on this trajectory: the same trial.
    assert abs(result.cost - ref.cost) <= 1e-9
    assert result.steps == ref.steps


LEARNER_SCHEDULE = """\
learner:
  ros__parameters:
    seed: 5
    max_trials: 1
    schedule:
      payload_start: 0.0
      payload_step: 0.25
      max_payload: 0.25
      timing_trials: 2
      pd_trials: 2
"""


@pytest.mark.parametrize("imitation", ["graph", "in_process"])
def test_learner_runs_a_trial_against_a_driver_written_from_the_contract(
        swapped: Processes, tmp_path: Path, imitation: str) -> None:
    from weightlift_ros.engine.imitation import imitate, imitation_program
    from weightlift_ros.engine.trial import run_trial
    from weightlift_ros.policy.motor_program import MotorProgram

    params = tmp_path / "learner.yaml"
    params.write_text(LEARNER_SCHEDULE)
    out = tmp_path / "out"
    if imitation == "in_process":
        # What an unfinished start over the graph left (crashed before config.json): not this run's.
        stale = out / "run_000"
        (stale / "bags" / "imitation").mkdir(parents=True)
        (stale / "imitation.json").write_text('{"switch_times": [1.0, 2.0]}')
    swapped.start("learner", [sys.executable, "-m", "weightlift_ros.nodes.learner", "--ros-args",
                              "--params-file", str(params), "-p", f"output_dir:={out}",
                              "-p", f"imitation:={imitation}"])
    learner = next(p for n, p, _ in swapped.procs if n == "learner")
    deadline = time.monotonic() + 120
    while learner.poll() is None and time.monotonic() < deadline:
        time.sleep(0.2)
    log = swapped.log("learner")
    assert learner.poll() == 0, log[-3000:]
    trials = list(out.glob("run_*/trials.jsonl"))
    assert len(trials) == 1, log[-3000:]
    records = [json.loads(line) for line in trials[0].read_text().splitlines()]
    assert len(records) == 1
    rec = records[0]
    # The initial program: from the imitation trial on this driver, or from the core model.
    info = trials[0].parent / "imitation.json"
    if imitation == "graph":
        times = json.loads(info.read_text())["switch_times"]
        assert times == pytest.approx(imitate(WORLD).switch_times, rel=0, abs=1e-12)
    else:
        assert not info.exists() and not (trials[0].parent / "bags" / "imitation").exists()
    config = json.loads((trials[0].parent / "config.json").read_text())
    want = imitation_program(WORLD).to_json()
    assert config["initial_program"].keys() == want.keys()
    for k, v in want.items():
        np.testing.assert_allclose(config["initial_program"][k], v, rtol=0, atol=1e-12, err_msg=k)
    ref = run_trial(WORLD, MotorProgram.from_json(rec["program"]), rec["payload"]).result
    if ref.outcome.startswith("contact"):     # this driver checks no contacts
        assert rec["outcome"] in ("goal", "timeout", "joint_limit"), rec
    else:
        assert rec["outcome"] == ref.outcome, rec
        assert abs(rec["cost"] - ref.cost) <= 1e-9, (rec, ref)


if __name__ == "__main__":
    sys.exit(driver_main())
