"""The simulator as a managed (lifecycle) node, in a real process driven through its
``~/change_state`` and ``~/get_state`` services: configure publishes sample 0 and nothing steps,
activate starts stepping, commands sent while inactive are never applied, deactivate zeroes the
held command, cleanup removes the interfaces, configure again brings them back. (``autostart``,
the default, coming up active: test_simulator_node.py; the rules of each transition - commands
dropped at activate, the held command zeroed at deactivate - in-process: test_driver_core.py.)"""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import pytest
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState

from test.ros_graph_client import GraphClient
from test.support.driver import DT, newest, status_with, step
from test.support.procs import Processes
from weightlift_ros.rosio import contract

pytestmark = [pytest.mark.ros]

NODE = contract.DRIVER_NODE


def state(c: GraphClient, timeout: float = 30.0) -> str:
    res = c._call(GetState, contract.node_name(NODE, "get_state"), GetState.Request(), timeout)
    return str(res.current_state.label)


def first_state(c: GraphClient) -> str | None:
    """The state, asked again while no answer comes: a node that has just come up can answer
    before discovery has matched this client's response reader, and that answer is lost (asking
    is idempotent, a transition is not: only this first look retries)."""
    try:
        return state(c, timeout=3.0)
    except TimeoutError:
        return None


def change(c: GraphClient, transition: int) -> bool:
    res = c._call(ChangeState, contract.node_name(NODE, "change_state"),
                  ChangeState.Request(transition=Transition(id=transition)))
    return bool(res.success)


def offered(c: GraphClient) -> set[str]:
    """The topics the driver publishes or subscribes, but the lifecycle's own."""
    names = {n for n, _ in c.node.get_publisher_names_and_types_by_node(NODE, "/")}
    names |= {n for n, _ in c.node.get_subscriber_names_and_types_by_node(NODE, "/")}
    return names - {contract.node_name(NODE, "transition_event"), "/rosout",
                    "/parameter_events"}


def send_acked(c: GraphClient, command: list[float], n: int = 1) -> None:
    """Commands that the driver's reader has acknowledged: they are in its queue."""
    c.wait_for(lambda: c.cmd_pub.get_subscription_count() >= 1, 10, "the driver's subscription")
    for _ in range(n):
        c.send_command(command)
    assert c.cmd_pub.wait_for_all_acked(), "the driver did not acknowledge the commands"


@pytest.fixture
def managed(processes: Processes, ros_domain: int) -> Iterator[GraphClient]:
    processes.start_module("simulator", "weightlift_ros.nodes.simulator", "--ros-args",
                           "-p", "mode:=lockstep", "-p", f"{contract.AUTOSTART}:=false")
    client = GraphClient(ros_domain)
    yield client
    client.close()


def test_transitions_and_commands_ignored_while_inactive(managed: GraphClient,
                                                         processes: Processes) -> None:
    c = managed
    assert c.wait_for(lambda: first_state(c), 60, "get_state") == "unconfigured"
    assert c.raw(contract.JOINT_STATES) == []      # no publisher before configure
    assert change(c, Transition.TRANSITION_CONFIGURE)
    assert state(c) == "inactive"
    t0 = newest(c)[0]                        # configure loaded the arm: sample 0
    res = c.trigger(contract.RESET)
    assert not res.success and "inactive" in res.message

    # Full torque sent while inactive: acknowledged by the driver, never applied.
    send_acked(c, [50.0, 50.0, 50.0], 5)
    assert change(c, Transition.TRANSITION_ACTIVATE)
    assert state(c) == "active"
    s = status_with(c, lambda s: s["_message"] == "waiting for the first command")
    assert s["ignored_commands"] == "5" and s["commands"] == "0" and s["steps"] == "0"
    assert newest(c)[0] == t0                       # none of the five stepped
    stamp, _, _, effort = step(c, [1.0, 2.0, 3.0], t0)
    assert stamp == t0 + DT
    np.testing.assert_array_equal(effort, [1.0, 2.0, 3.0])

    # Deactivate: no stepping, and the held command is zeroed.
    assert change(c, Transition.TRANSITION_DEACTIVATE)
    assert state(c) == "inactive"
    assert status_with(c, lambda s: s["_message"] == "inactive")
    send_acked(c, [-50.0, -50.0, -50.0], 3)
    assert change(c, Transition.TRANSITION_ACTIVATE)
    s = status_with(c, lambda s: s["_message"] != "inactive")
    assert s["ignored_commands"] == "8" and s["steps"] == "1"
    assert newest(c)[0] == stamp                    # nothing stepped
    # A rejected command holds the held command: zero since the deactivation, not [1, 2, 3].
    stamp2, _, _, effort = step(c, [math.nan, 0.0, 0.0], stamp)
    assert stamp2 == stamp + DT
    np.testing.assert_array_equal(effort, [0.0, 0.0, 0.0])
    assert c.reset() > stamp2                       # active: ~/reset works again

    # Cleanup releases the interfaces; configure brings them back.
    assert change(c, Transition.TRANSITION_DEACTIVATE)
    assert change(c, Transition.TRANSITION_CLEANUP)
    assert state(c) == "unconfigured"
    c.wait_for(lambda: not offered(c), 10, "the driver's topics released")
    c.clear()
    assert change(c, Transition.TRANSITION_CONFIGURE)
    c.wait_for(lambda: {contract.JOINT_STATES, contract.COMMANDS, contract.DIAGNOSTICS}
               <= offered(c), 10, "the driver's topics again")
    assert change(c, Transition.TRANSITION_ACTIVATE)
    t1 = c.reset()
    assert step(c, [0.5, 0.0, 0.0], t1)[0] == t1 + DT
    assert change(c, Transition.TRANSITION_ACTIVE_SHUTDOWN)
    assert state(c) == "finalized"
    c.wait_for(lambda: not offered(c), 10, "the driver's topics released at shutdown")
    assert processes.procs[0][1].poll() is None     # finalized, not crashed
