"""Clients of the driver and the controller (docs/interfaces.md), for any node whose executor spins
in another thread: the learner, ``replay --verify`` and the benchmarks.

Every call waits for its answer at most ``timeout`` s, can be interrupted by a stop event, and
turns a refusal or a malformed answer into :class:`CallError` naming the call.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import GetParameters, SetParameters, SetParametersAtomically
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger

from weightlift_ros.nodes.errors import CallError, Interrupted, NodeVanished
from weightlift_ros.policy.motor_program import MotorProgram
from weightlift_ros.rosio import contract
from weightlift_ros.rosio.errors import ContractError
from weightlift_ros.sim.noise import SensorNoise


class Caller:
    """Service calls from a thread that is not the node's executor. ``vanished`` (if given) names
    a node of the graph that is gone: a call waiting for an answer then ends at once with
    :class:`NodeVanished` instead of at its time-out."""

    def __init__(self, node: Node, timeout: float, stop: threading.Event | None = None,
                 vanished: Callable[[], str | None] | None = None) -> None:
        self.node = node
        self.timeout = timeout
        self.stop = stop or threading.Event()
        self.vanished = vanished or (lambda: None)

    def wait(self, future: Any, what: str, timeout: float | None = None,
             interruptible: bool = True) -> Any:
        done = threading.Event()
        future.add_done_callback(lambda _f: done.set())
        limit = self.timeout if timeout is None else timeout
        deadline = time.monotonic() + limit
        while not done.wait(0.05):
            if interruptible and self.stop.is_set():
                raise Interrupted
            if (gone := self.vanished()) is not None:
                raise NodeVanished(f"{what}: {gone}")
            if time.monotonic() > deadline:
                raise CallError(f"{what}: no answer within {limit:g} s")
        exc = future.exception()
        if exc is not None:
            raise CallError(f"{what}: {exc}")
        return future.result()

    def call(self, client: Any, request: Any, what: str, interruptible: bool = True) -> Any:
        # Also when interrupted (a learner stopping must still stop the controller): briefly.
        timeout = self.timeout if interruptible else min(2.0, self.timeout)
        return self.wait(client.call_async(request), what, timeout, interruptible)

    def trigger(self, client: Any, what: str, interruptible: bool = True) -> str:
        res = self.call(client, Trigger.Request(), what, interruptible)
        if not res.success:
            raise CallError(f"{what} refused: {res.message}")
        return str(res.message)

    def wait_for_services(self, clients: list[Any], within: float,
                          hint: Callable[[Any], str] = lambda _c: " (is the graph running?)"
                          ) -> None:
        """Until every client's service is up, at most ``within`` s in all."""
        deadline = time.monotonic() + within
        for c in clients:
            while not c.wait_for_service(timeout_sec=0.2):
                if self.stop.is_set():
                    raise Interrupted
                if time.monotonic() > deadline:
                    raise CallError(f"service {c.srv_name} not available within {within:g} s"
                                    f"{hint(c)}")


def set_parameters(caller: Caller, client: Any, params: list[Parameter], what: str) -> None:
    res = caller.call(client, SetParameters.Request(
        parameters=[p.to_parameter_msg() for p in params]), what)
    for prm, r in zip(params, res.results, strict=True):
        if not r.successful:
            raise CallError(f"{what}: rejected {prm.name}: {r.reason}")


class DriverClient:
    """The driver's ``~/reset`` and the parameters the learner sets before it."""

    def __init__(self, node: Node, caller: Caller) -> None:
        self.caller = caller
        self.reset_cli = node.create_client(Trigger, contract.relative(contract.RESET))
        self.set_cli = node.create_client(
            SetParameters, contract.parameter_service(contract.DRIVER_NODE, "set_parameters"))
        self.get_cli = node.create_client(
            GetParameters, contract.parameter_service(contract.DRIVER_NODE, "get_parameters"))

    @property
    def services(self) -> list[Any]:
        return [self.reset_cli, self.set_cli]

    def configure(self, payload: float, noise: SensorNoise) -> None:
        """The payload and sensor noise of the next reset."""
        set_parameters(self.caller, self.set_cli, [
            Parameter(contract.PAYLOAD_MASS, Parameter.Type.DOUBLE, float(payload)),
            Parameter(contract.NOISE_Q_STD, Parameter.Type.DOUBLE, float(noise.q_std)),
            Parameter(contract.NOISE_QD_STD, Parameter.Type.DOUBLE, float(noise.qd_std)),
            Parameter(contract.NOISE_SEED, Parameter.Type.INTEGER, int(noise.seed))],
            "set driver parameters")

    def reset(self) -> int:
        """Reset the arm; the stamp of sample 0 after it."""
        msg = self.caller.trigger(self.reset_cli, "reset")
        try:
            return contract.parse_reset_answer(msg)
        except ContractError as e:
            raise CallError(str(e)) from None

    def mode(self) -> str:
        """The driver's ``mode`` parameter; ``unknown`` for a driver without one."""
        if not self.get_cli.wait_for_service(timeout_sec=1.0):
            return contract.UNKNOWN_MODE
        try:
            res = self.caller.call(self.get_cli, GetParameters.Request(names=[contract.MODE]),
                                   "get mode")
        except CallError:
            return contract.UNKNOWN_MODE
        if res.values and res.values[0].type == ParameterType.PARAMETER_STRING:
            return str(res.values[0].string_value)
        return contract.UNKNOWN_MODE


def program_parameters(program: MotorProgram) -> list[Parameter]:
    """The controller's policy parameters for ``program`` (its named fields)."""
    return [Parameter(name, Parameter.Type.DOUBLE_ARRAY if isinstance(v, list)
                      else Parameter.Type.DOUBLE, v) for name, v in program.to_fields().items()]


class ControllerClient:
    """The controller's policy parameters and its ``~/start_trial``, ``~/start_imitation`` and
    ``~/stop``."""

    def __init__(self, node: Node, caller: Caller) -> None:
        self.caller = caller
        self.policy_cli = node.create_client(SetParametersAtomically, contract.parameter_service(
            contract.CONTROLLER_NODE, "set_parameters_atomically"))
        self.start_cli = node.create_client(Trigger, contract.relative(contract.START_TRIAL))
        self.imitation_cli = node.create_client(Trigger, contract.relative(contract.START_IMITATION))
        self.stop_cli = node.create_client(Trigger, contract.relative(contract.STOP))

    @property
    def services(self) -> list[Any]:
        return [self.policy_cli, self.start_cli, self.stop_cli]

    def set_policy(self, program: MotorProgram) -> None:
        res = self.caller.call(self.policy_cli, SetParametersAtomically.Request(
            parameters=[p.to_parameter_msg() for p in program_parameters(program)]), "set policy")
        if not res.result.successful:
            raise CallError(f"controller rejected the policy: {res.result.reason}")

    def start(self, imitation: bool = False) -> None:
        self.caller.trigger(self.imitation_cli if imitation else self.start_cli,
                            contract.START_IMITATION_SERVICE if imitation
                            else contract.START_TRIAL_SERVICE)

    def stop(self, interruptible: bool = True) -> contract.StopAnswer:
        msg = self.caller.trigger(self.stop_cli, contract.STOP_SERVICE, interruptible)
        try:
            return contract.parse_stop_answer(msg)
        except ContractError as e:
            raise CallError(str(e)) from None
