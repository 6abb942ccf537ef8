"""The operator of a bare arm, as the driver adapter asks for one (docs/real_arm.md, "The bare arm
and the adapter"). On hardware a person mounts each payload the learner asks for and, where
homing cannot bring the arm back (a heavy arm that swung over the top onto the support), puts it
back at its start by hand; the adapter's reset then fails, saying what is needed. Beside a bare
simulator, the node ``operator_node`` names stands in for that person: its ``payload_mass``
parameter mounts the payload and its ``~/place_at_start`` service puts the arm at the start at
rest, its clock going on (a bare simulator offers nothing else beyond ros2_control's topics)."""

from __future__ import annotations

from collections.abc import Callable

from rcl_interfaces.srv import SetParameters
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.client import Client
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger

from weightlift_ros.nodes.clients import Caller
from weightlift_ros.nodes.errors import CallError
from weightlift_ros.rosio import contract
from weightlift_ros.rosio.errors import ContractError


class StandIn:
    """A simulator standing in for the operator (``node``); ``timeout()``: s to wait for its
    answers (the adapter's ``sample_timeout``, read at each call)."""

    def __init__(self, adapter: Node, node: str, timeout: Callable[[], float]) -> None:
        self.node = node
        self._adapter = adapter
        self._timeout = timeout
        self._payload_cli = adapter.create_client(
            SetParameters, contract.parameter_service(node, "set_parameters"),
            callback_group=MutuallyExclusiveCallbackGroup())
        self._place_cli = adapter.create_client(
            Trigger, contract.relative(contract.node_name(node, contract.PLACE_AT_START_SERVICE)),
            callback_group=MutuallyExclusiveCallbackGroup())

    def _caller(self, cli: Client, what: str) -> Caller | str:
        """A caller for ``cli`` (the adapter's service callback waits on the answer while its
        executor's other threads take it), or why not: no such service."""
        if not cli.wait_for_service(timeout_sec=self._timeout()):
            return f"{self.node}: no {what} service"
        return Caller(self._adapter, self._timeout())

    def mount(self, payload: float) -> str:
        """'' once the stand-in carries ``payload`` kg, else why not."""
        caller = self._caller(self._payload_cli, "set_parameters")
        if isinstance(caller, str):
            return caller
        req = SetParameters.Request(parameters=[
            Parameter(contract.PAYLOAD_MASS, Parameter.Type.DOUBLE, payload).to_parameter_msg()])
        try:
            result = caller.call(self._payload_cli, req, f"{self.node} set_parameters").results[0]
        except CallError as e:
            return str(e)
        return "" if result.successful else (
            f"{self.node} rejected payload_mass {payload:g}: {result.reason}")

    def place_at_start(self) -> tuple[int, str]:
        """The arm put at its start at rest: the stamp of its first sample there, or -1 and why
        not."""
        what = contract.PLACE_AT_START_SERVICE
        caller = self._caller(self._place_cli, what)
        if isinstance(caller, str):
            return -1, caller
        try:
            return contract.parse_reset_answer(caller.trigger(self._place_cli,
                                                              f"{self.node} {what}")), ""
        except (CallError, ContractError) as e:
            return -1, str(e)
