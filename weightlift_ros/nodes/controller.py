"""The motor-program controller (node ``motor_program``, docs/interfaces.md): a thin ROS shell over
:meth:`weightlift_ros.policy.motor_program.MotorProgram.command`.

``~/start_trial`` arms it: the first ``/joint_states`` sample taken after that is t = 0 (announced
on ``/motor_program/trial_start``), and from then on every sample with a newer stamp than the last
one answered gets exactly one command, tau = MotorProgram.command(seconds(stamp - t0), q, qd).
``~/stop`` disarms it. The policy is a set of ROS parameters, validated on set through the core's
MotorProgram; a rejected set leaves the old policy in place.

``~/start_imitation`` arms it for the imitation trial instead (paper §3.2, the core's
:class:`~weightlift_ros.policy.imitation.ImitationPolicy`): PD to the policy's via points, then its goal, each
with W = I and the policy's kp, kv and torque limit, switching when the largest joint error falls
below ``convergence_threshold_deg`` of ``arm_file``; the policy's gains and switch times are not
used. ``~/stop`` then also answers ``switch_times=[...]``: the times (s since t = 0) at which the
controllers converged, for the learner to build the initial motor program from.

The samples are answered in the DDS receive thread as they arrive with
``WEIGHTLIFT_DDS_THREAD=1`` where the private rcl API allows it (nodes/receive.py), else by a
thread of its own
(:class:`~weightlift_ros.nodes.hot.HotSubscriptions`); the services and parameters by the
executor; arming and disarming are handed to that thread, which holds the hot loop's lock while
it runs them.
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, Header
from std_srvs.srv import Trigger

from weightlift_ros.engine.imitation import imitation_program
from weightlift_ros.engine.trial import Policy
from weightlift_ros.model.errors import ConfigError
from weightlift_ros.model.units import seconds
from weightlift_ros.nodes import descriptors, hot, qos, runner
from weightlift_ros.nodes.defaults import Defaults, graph_world
from weightlift_ros.nodes.errors import StartupError
from weightlift_ros.policy.imitation import ImitationPolicy
from weightlift_ros.policy.motor_program import PROGRAM_FIELDS, MotorProgram
from weightlift_ros.rosio import cdr, contract, errors

# The controller's policy parameters are the motor program's named fields (one codec).
POLICY_PARAMS = tuple(PROGRAM_FIELDS)
ARRAY_PARAMS = ("via_points", "goal", "gains", "switch_times", "final_target")
SIZE_HINT = " (set via_points, gains and switch_times together, atomically, when N changes)"
# samples answered in one go before the loop runs the requests handed over (nodes/hot.py)
ANSWER_BATCH = 64


# The program's fields are swapped in whole when a set is accepted (_after_set); the learner
# sets a trial's program before ~/start_trial.
PROGRAM_TAKES_EFFECT = "a new value takes effect at once (the next command)"


def program_from(values: dict[str, Any]) -> MotorProgram:
    return MotorProgram.from_fields(values, size_hint=SIZE_HINT)


class MotorProgramController(runner.HotNode):
    def __init__(self) -> None:
        super().__init__(contract.CONTROLLER_NODE)
        try:
            d = Defaults(contract.CONTROLLER_NODE)
            self.declare_parameter("arm_file", str(d["arm_file"]), descriptors.string_descriptor(
                "arm and task parameter file for the default program (the imitation trial's)",
                True))
            self.declare_parameter("arena_file", str(d["arena_file"]), descriptors.string_descriptor(
                "arena parameter file for the default program", True))
            self.declare_parameter("rt_priority", int(d["rt_priority"]), descriptors.int_descriptor(
                "SCHED_FIFO priority of the command thread for a realtime graph (0: normal "
                "scheduling); the node's other threads run one below", 0, 98, read_only=True))
            world = graph_world(str(self.get_parameter("arm_file").value),
                               str(self.get_parameter("arena_file").value))
            default = imitation_program(world)
        except (ConfigError, RuntimeError) as e:
            raise StartupError(str(e)) from None
        self.world = world
        self.joint_names = world.arm.joint_names
        for name, value in default.to_fields().items():
            (lo, hi), unit, text = PROGRAM_FIELDS[name]
            u = f" {unit}" if unit else ""
            if name in ARRAY_PARAMS:
                d = descriptors.float_array_descriptor(
                    f"{text}; each in [{lo:g}, {hi:g}]{u}; {PROGRAM_TAKES_EFFECT}")
            else:
                d = descriptors.float_descriptor(f"{text} ({unit}); {PROGRAM_TAKES_EFFECT}", lo, hi)
            self.declare_parameter(name, value, d)
        try:
            self.program = program_from(self._values())
        except ValueError as e:
            raise StartupError(str(e)) from None
        self.add_on_set_parameters_callback(self._on_set)
        self.add_post_set_parameters_callback(self._after_set)

        self.hot_group = hot.HotCallbackGroup()
        self.cmd_pub = self.create_publisher(Float64MultiArray, contract.relative(contract.COMMANDS),
                                              qos.COMMANDS_QOS)
        self.start_pub = self.create_publisher(Header, contract.private(contract.TRIAL_START_TOPIC),
                                                qos.TRIAL_START_QOS)
        self.js_sub = self.create_subscription(JointState, contract.relative(contract.JOINT_STATES),
                                               lambda _m: None,
                                               qos.JOINT_STATES_QOS, callback_group=self.hot_group,
                                               raw=True)
        self.hot = hot.HotSubscriptions(self, [self.js_sub], self.hot_group, dds_thread=True)
        self.requests = hot.HotRequests(self.hot)
        self.create_service(Trigger, contract.private(contract.START_TRIAL_SERVICE), self._on_start)
        self.create_service(Trigger, contract.private(contract.START_IMITATION_SERVICE),
                            self._on_start_imitation)
        self.create_service(Trigger, contract.private(contract.STOP_SERVICE), self._on_stop)

        # Hot-thread state.
        self.armed = False
        self.imitation: ImitationPolicy | None = None   # armed for the imitation trial
        self.t0_ns: int | None = None
        self.last_ns: int | None = None
        self.answered = 0
        self.bad_samples = 0
        self.reader = cdr.JointStateReader(self.joint_names)
        self.command = cdr.CommandWriter()
        self.tau = np.zeros(3)
        self.loop = hot.HotThread("motor_program command loop", self._loop, self.hot,
                                  self.get_logger(), serve=self._answer)
        self.loop.start(int(self.get_parameter("rt_priority").value))
        self.get_logger().info(
            f"motor program ready: {self.program.n_controllers} controllers, switch times "
            f"{[round(float(t), 4) for t in self.program.switch_times]} s")

    # --- parameters ---------------------------------------------------------------------
    def _values(self, changes: list[Parameter] | None = None) -> dict[str, Any]:
        values = {n: self.get_parameter(n).value for n in POLICY_PARAMS}
        for p in changes or []:
            if p.name in values:
                values[p.name] = p.value
        return values

    def _on_set(self, params: list[Parameter]) -> SetParametersResult:
        if not any(p.name in POLICY_PARAMS for p in params):
            return descriptors.accepted()
        try:
            program_from(self._values(params))
        except ValueError as e:
            return descriptors.rejected(str(e))
        return descriptors.accepted()

    def _after_set(self, params: list[Parameter]) -> None:
        if any(p.name in POLICY_PARAMS for p in params):
            # Validated in _on_set; one reference swap, so the step sees the old or the new one.
            self.program = program_from(self._values())

    # --- services -----------------------------------------------------------------------
    def _arm(self, imitation: ImitationPolicy | None) -> None:
        self.imitation = imitation
        self.armed = True
        self.t0_ns = None
        self.last_ns = None
        self.answered = 0

    def _disarm(self) -> tuple[int, int | None, ImitationPolicy | None]:
        self.armed = False
        imitation, self.imitation = self.imitation, None    # a second stop names no times
        return self.answered, self.t0_ns, imitation

    def _start(self, imitation: ImitationPolicy | None, res: Trigger.Response) -> Trigger.Response:
        try:
            self.requests.call(lambda: self._arm(imitation))
        except TimeoutError as e:
            res.success, res.message = False, str(e)
            return res
        res.success = True
        res.message = contract.start_answer(imitation is not None)
        return res

    def _on_start(self, _req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        return self._start(None, res)

    def _on_start_imitation(self, _req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        return self._start(ImitationPolicy.of(self.world, self.program), res)

    def _on_stop(self, _req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        try:
            answered, t0, imitation = self.requests.call(self._disarm)
        except TimeoutError as e:
            res.success, res.message = False, str(e)
            return res
        res.success = True
        res.message = contract.stop_answer(contract.StopAnswer(
            answered, t0, None if imitation is None else list(imitation.switch_times)))
        return res

    # --- the hot loop -------------------------------------------------------------------
    def _loop(self) -> None:
        hot, stop, lock, pending, answer = (self.hot, self.loop.stop, self.loop.lock,
                                            self.requests.run_pending, self._answer)
        while not stop.is_set():
            hot.wait(200_000_000)
            with lock:
                pending()
                answer()

    def _answer(self) -> None:
        """The samples waiting, answered (under the loop's lock, in whichever thread has it), at
        most ANSWER_BATCH before the loop runs the requests handed over again: on a realtime arm
        a controller slower than 1 kHz (a loaded machine) always has another sample waiting,
        and a stop would never get its turn."""
        hot, reader, tau, command = self.hot, self.reader, self.tau, self.command
        for _ in range(ANSWER_BATCH):
            if (b := hot.take(0)) is None:
                return
            if not self.armed:
                continue
            try:
                stamp = reader.read(b)
            except errors.CdrError as e:
                self.bad_samples += 1
                self.get_logger().warn(f"ignored a sample: {e}", throttle_duration_sec=1.0)
                continue
            if self.t0_ns is None:
                self.t0_ns = stamp
                self._announce(stamp)
            elif self.last_ns is not None and stamp <= self.last_ns:
                continue            # answered already (lockstep re-publishes sample 0)
            self.last_ns = stamp
            # The program is read per sample: a policy set while armed takes effect at once
            # (an imitation trial keeps the targets it was armed with).
            policy: Policy = self.imitation or self.program
            policy.command(seconds(stamp - self.t0_ns), reader.q, reader.qd, tau)
            command.data[:] = tau
            self.cmd_pub.publish(command.serialized())
            self.answered += 1
        hot.wake()                  # more may be waiting: the loop comes back for them

    def _announce(self, stamp: int) -> None:
        msg = Header()
        msg.stamp.sec, msg.stamp.nanosec = stamp // 1_000_000_000, stamp % 1_000_000_000
        self.start_pub.publish(msg)



def main(args: list[str] | None = None) -> int:
    return runner.run_hot_node(MotorProgramController, args)


if __name__ == "__main__":
    sys.exit(main())
