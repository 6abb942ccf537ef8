"""The operator of a bare arm, as the driver adapter asks for one (docs/real_arm.md, "The bare arm
and the adapter"). On hardware a person mounts each payload the learner asks for and, where
homing cannot bring the arm back (a heavy arm that swung over the top onto the support), puts it
back at its start by hand; the adapter's reset then fails, saying what is needed. Beside a bare
simulator, the node ``operator_node`` names stands in for that person: its ``payload_mass``
parameter mounts the payload and its ``~/place_at_start`` service puts the arm at the start at
rest, its clock going on (a bare simulator offers nothing else beyond ros2_control's topics)."""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

from rcl_interfaces.srv import SetParameters
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.client import Client
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger

from weightlift_ros.rosio import contract
from weightlift_ros.rosio.errors import ContractError


class StandIn:
    """A simulator standing in for the operator (``node``); ``timeout()``: s to wait for its
    answers (the adapter's ``sample_timeout``)."""

    def __init__(self, adapter: Node, node: str, timeout: Callable[[], float]) -> None:
        self.node = node
        self._timeout = timeout
        self._payload_cli = adapter.create_client(
            SetParameters, contract.parameter_service(node, "set_parameters"),
            callback_group=MutuallyExclusiveCallbackGroup())
        self._place_cli = adapter.create_client(
            Trigger, contract.relative(contract.node_name(node, contract.PLACE_AT_START_SERVICE)),
            callback_group=MutuallyExclusiveCallbackGroup())

    def _call(self, cli: Client, req: Any, what: str) -> tuple[Any, str]:
        """The answer to ``req``, or None and why not. Waits on an event, not a spin: the caller
        is a service callback on the adapter's executor."""
        if not cli.wait_for_service(timeout_sec=self._timeout()):
            return None, f"{self.node}: no {what} service"
        done = threading.Event()
        fut = cli.call_async(req)
        fut.add_done_callback(lambda _f: done.set())
        if not done.wait(self._timeout()) or fut.result() is None:
            return None, f"{self.node}: {what} did not answer"
        return fut.result(), ""

    def mount(self, payload: float) -> str:
        """'' once the stand-in carries ``payload`` kg, else why not."""
        req = SetParameters.Request(parameters=[
            Parameter(contract.PAYLOAD_MASS, Parameter.Type.DOUBLE, payload).to_parameter_msg()])
        res, why = self._call(self._payload_cli, req, "set_parameters")
        if why:
            return why
        result = res.results[0]
        return "" if result.successful else (
            f"{self.node} rejected payload_mass {payload:g}: {result.reason}")

    def place_at_start(self) -> tuple[int, str]:
        """The arm put at its start at rest: the stamp of its first sample there, or -1 and why
        not."""
        res, why = self._call(self._place_cli, Trigger.Request(), contract.PLACE_AT_START_SERVICE)
        if why:
            return -1, why
        if not res.success:
            return -1, f"{self.node}: {res.message}"
        try:
            return contract.parse_reset_answer(res.message), ""
        except ContractError as e:
            return -1, f"{self.node}: {e}"
