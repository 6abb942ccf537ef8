"""Who else is in the graph: one graph per ROS domain and namespace, and a vanished node named in
seconds (docs/interfaces.md, "One graph per domain and namespace"; docs/running.md).

- :func:`clash`: another node with one of the graph's names in this node's namespace, or a second
  publisher of the commands or the joint states - two graphs mixed, each one's trials off.
- :class:`Liveliness`: the driver's ``/robot_description`` and the controller's
  ``/motor_program/trial_start`` publishers offer a liveliness lease
  (:data:`~weightlift_ros.rosio.contract.LIVELINESS_LEASE`); a reader of each learns within the
  lease that its writer's process is gone, where the node list keeps a SIGKILLed node for the
  DDS participant lease (5 s: config/fastdds.xml) and a service call only times out.
- :class:`SoleDriver`: a driver refuses to start, and to reset, beside another live driver.
- :func:`probe` (``python -m weightlift_ros.nodes.presence``): the nodes seen in some domains, for
  ``weightlift graph`` to pick a free domain or check the one it is given.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import rclpy
from rclpy.clock import Clock
from rclpy.context import Context
from rclpy.event_handler import QoSLivelinessChangedInfo, SubscriptionEventCallbacks
from rclpy.node import Node
from std_msgs.msg import Header, String

from weightlift_ros.nodes import dds_profile, qos
from weightlift_ros.rosio import contract

GRAPH_NODES = (contract.DRIVER_NODE, contract.CONTROLLER_NODE, contract.LEARNER_NODE)
# the single-writer topics: a second publisher means a second graph (or a stray command source)
SINGLE_WRITER = {contract.COMMANDS: "command publisher", contract.JOINT_STATES: "joint state publisher"}


def how_to_move() -> str:
    return ("start it in another ROS_DOMAIN_ID or namespace (weightlift graph --namespace NAME, "
            "ros2 launch ... namespace:=NAME, --ros-args -r __ns:=/NAME)")


def clash(node: Node, names: Sequence[str] = GRAPH_NODES,
          topics: Sequence[str] = tuple(SINGLE_WRITER)) -> str | None:
    """One line naming what makes this graph not the only one in its domain and namespace - a
    second node called one of ``names`` there (this node counts itself), or a second publisher of
    one of the single-writer ``topics`` - or None."""
    ns = node.get_namespace()
    domain = node.context.get_domain_id()
    where = f"ROS_DOMAIN_ID={domain}, namespace {ns}"
    seen = [n for n, s in node.get_node_names_and_namespaces() if s == ns]
    for name in names:
        if seen.count(name) > 1:
            return (f"{seen.count(name)} nodes named {contract.full_node_name(name, ns)} in "
                    f"{where}: one graph per domain and namespace; {how_to_move()}")
    for topic in topics:
        what = SINGLE_WRITER[topic]
        pubs = node.get_publishers_info_by_topic(contract.resolve(topic, ns))
        if topic == contract.COMMANDS:
            # the driver's own commands are no second graph: an adapter homes a bare arm with them
            pubs = [p for p in pubs if not (p.node_name == contract.DRIVER_NODE
                                            and p.node_namespace == ns)]
        if len(pubs) > 1:
            # as the graph reports them (a vanished process's may be _NODE_NAMESPACE_UNKNOWN_)
            who = ", ".join(sorted(f"{p.node_namespace.rstrip('/')}/{p.node_name}" for p in pubs))
            return (f"{len(pubs)} {what}s on {contract.resolve(topic, ns)} ({who}) in {where}: "
                    f"one graph per domain and namespace; {how_to_move()}")
    return None


def after_joining(joined: float, window: float = contract.DISCOVERY_WINDOW) -> None:
    """Wait until ``window`` s have passed since ``joined`` (time.monotonic() when the process
    made its node): before that, no other node in the list is no sign of no other graph."""
    time.sleep(max(0.0, joined + window - time.monotonic()))


# s a clash must last before a node acts on it: discovery can show a publisher before its node's
# name (as _NODE_NAME_UNKNOWN_: seen for the adapter's commands 2 s after it started, on a loaded
# machine), which would look like a second one
CLASH_HOLD = 3.0


def lasting_clash(node: Node, hold: float = CLASH_HOLD) -> str | None:
    """:func:`clash` seen on every look (every 0.2 s) for ``hold`` s; None as soon as one look
    finds none."""
    other = clash(node)
    deadline = time.monotonic() + hold
    while other is not None and time.monotonic() < deadline:
        time.sleep(0.2)
        other = clash(node)
    return other


class AliveWriters:
    """How many writers of a leased topic are alive, as a reader with that lease sees them:
    unlike the node list, a killed process leaves this count within the lease. The node's own
    writer is in the count only now and then: Fast DDS's automatic assertions do not reach a
    reader in the writer's own participant (a lone writer's own reader counted it alive for the
    2 s lease after it wrote, then not; a lone simulator's count went 1, 0, 0, 1, 0, 0 in looks
    2 s apart), so only a count above 1 says for sure that another is alive."""

    def __init__(self, node: Node, topic: str, msg: type) -> None:
        self.count = 0
        self.subscription = node.create_subscription(
            msg, contract.relative(topic), _ignore, qos.profile(topic, lease=True),
            event_callbacks=SubscriptionEventCallbacks(liveliness=self._changed))

    def _changed(self, info: QoSLivelinessChangedInfo) -> None:
        self.count = info.alive_count


# s after a driver starts to look for another graph in its domain and namespace (discovery on
# localhost takes well under a second; the learner checks again before every trial), and how many
# looks: discovery on a loaded machine can take longer than one
STARTUP_LOOK = 2.0
STARTUP_LOOKS = 15


# s after its start within which a driver takes another that it sees for one that was there
# first (discovery on localhost takes under a second with the graph's profile: config/fastdds.xml);
# one first seen after it joined later, and that one's own looks are to refuse it
JOINED_BEFORE = 3 * STARTUP_LOOK


@dataclass
class StartupLooks:
    """The rule of a driver's startup looks (:class:`SoleDriver`), on the times of the looks
    (``now``, s on one monotonic clock; ``started``: when the driver started looking).
    :meth:`another` takes what a look saw - whether :func:`clash` names a second driver node or
    joint state publisher (``clashing``), how many nodes have the driver's name (``named``), the
    live /robot_description writers counted (``alive``) - and says whether another live driver
    was here first:

    - a second live writer beside a clash (``alive`` above 1), or a second node of the driver's
      name on every look for longer than ``lasting`` (a killed one leaves the node list within
      the participant lease: this driver's own writer is not always in ``alive``);
    - and the clash first seen within JOINED_BEFORE of ``started``: a driver seen first later
      came after this one, which goes on (the other refuses itself).

    A second joint state publisher that is no driver (a test's, a played bag's) is not refused
    for lasting."""

    started: float
    lasting: float
    since: float | None = None          # the look that first saw two nodes of the driver's name
    first_clash: float | None = None    # the look that first saw any clash

    def another(self, now: float, clashing: bool, named: int, alive: int) -> bool:
        if clashing and self.first_clash is None:
            self.first_clash = now
        if self.first_clash is not None and self.first_clash - self.started > JOINED_BEFORE:
            return False
        self.since = None if named < 2 else (now if self.since is None else self.since)
        return clashing and (alive > 1 or (self.since is not None and now - self.since > self.lasting))


class SoleDriver:
    """A driver's rule that it is the only live one in its domain and namespace: :meth:`other`
    names another on demand (at each reset: two drivers mixed, a trial would be neither one's),
    and a timer on ``clock`` looks every STARTUP_LOOK s for STARTUP_LOOKS looks after the start,
    calling ``refuse(why)`` if it finds one (the running one refuses resets while both are up).

    A node whose process was killed stays in the node list for the DDS participant lease (5 s:
    config/fastdds.xml) - a driver, or a learner, restarted after it must go on. So another
    driver counts when it is in the node list and either its /robot_description writer is alive
    (:class:`AliveWriters` above 1) or a node of the driver's name has stayed in the list on
    every look for longer than the participant lease and two looks: a killed one would have
    left it by then (after the lease, or a little more on a loaded machine:
    test/test_dds_profile.py). The second sign is the one that holds when this driver's own
    writer is out of its count (a second simulator once ran on for 60 s beside a live one, its
    15 looks all at a count of 1). Only a driver that saw the other early refuses itself: the
    one that was there first goes on (:class:`StartupLooks`)."""

    def __init__(self, node: Node, refuse: Callable[[str], None], clock: Clock) -> None:
        self._node, self._refuse, self._looks = node, refuse, 0
        self._alive = AliveWriters(node, contract.ROBOT_DESCRIPTION, String)
        self._rule = StartupLooks(time.monotonic(),
                                  lasting=dds_profile.participant_lease() + 2 * STARTUP_LOOK)
        self._timer = node.create_timer(STARTUP_LOOK, self._look, clock=clock)

    def _clash(self) -> str | None:
        return clash(self._node, (contract.DRIVER_NODE,), (contract.JOINT_STATES,))

    def other(self) -> str | None:
        other = self._clash()
        return other if other is not None and self._alive.count > 1 else None

    def _look(self) -> None:
        self._looks += 1
        ns = self._node.get_namespace()
        named = [n for n, s in self._node.get_node_names_and_namespaces()
                 if s == ns].count(contract.DRIVER_NODE)
        other = self._clash()
        if self._rule.another(time.monotonic(), other is not None, named, self._alive.count):
            self._timer.cancel()
            self._refuse(str(other))
        elif self._looks >= STARTUP_LOOKS:
            self._timer.cancel()
            # what the last look saw: in a log that should have ended in a refusal, which sign
            # of another driver was missing
            self._node.get_logger().info(
                f"no other driver here in {self._looks} looks over "
                f"{self._looks * STARTUP_LOOK:.0f} s (last look: {named} node(s) named "
                f"{contract.full_node_name(contract.DRIVER_NODE, ns)}, {self._alive.count} live "
                f"{contract.resolve(contract.ROBOT_DESCRIPTION, ns)} writer(s) counted)")

    def destroy(self) -> None:
        self._node.destroy_timer(self._timer)
        self._node.destroy_subscription(self._alive.subscription)


class Liveliness:
    """The driver's and the controller's liveliness as this node's reader of their leased topics
    sees it: :meth:`vanished` names a node that was alive and is no longer, :meth:`alive` says
    whether both are. The callbacks run in the node's executor thread."""

    def __init__(self, node: Node) -> None:
        ns = node.get_namespace()
        self._lock = threading.Lock()
        # node name -> [alive writers, ever alive, when it lapsed (monotonic) or None]
        self._state: dict[str, list[object]] = {}
        self._names: dict[str, str] = {}
        for name, topic, msg in ((contract.DRIVER_NODE, contract.ROBOT_DESCRIPTION, String),
                                 (contract.CONTROLLER_NODE, contract.TRIAL_START, Header)):
            self._state[name] = [0, False, None]
            self._names[name] = contract.full_node_name(name, ns)
            node.create_subscription(
                msg, contract.relative(topic), _ignore, qos.profile(topic, lease=True),
                event_callbacks=SubscriptionEventCallbacks(liveliness=self._changed(name)))

    def _changed(self, name: str):  # type: ignore[no-untyped-def]
        def on_change(info: QoSLivelinessChangedInfo) -> None:
            with self._lock:
                st = self._state[name]
                st[0] = info.alive_count
                if info.alive_count > 0:
                    st[1], st[2] = True, None
                elif st[1] and st[2] is None:
                    st[2] = time.monotonic()
        return on_change

    def vanished(self) -> str | None:
        """``the driver /ns/arm_simulator vanished (liveliness lost N s ago)`` for the first node
        that was alive and is gone, else None."""
        with self._lock:
            for name, (_alive, _ever, lapsed) in self._state.items():
                if lapsed is not None:
                    role = "driver" if name == contract.DRIVER_NODE else "controller"
                    ago = time.monotonic() - float(lapsed)  # type: ignore[arg-type]
                    return (f"the {role} {self._names[name]} vanished (its liveliness lapsed "
                            f"{ago:.1f} s ago: process killed or hung)")
        return None

    def alive(self) -> bool:
        with self._lock:
            return all(int(st[0]) > 0 for st in self._state.values())  # type: ignore[call-overload]


def _ignore(_msg: object) -> None:
    """The liveliness readers' callback: their messages are not needed here."""


# --- the probe of weightlift graph ----------------------------------------------------------
def probe(domains: Sequence[int], wait: float) -> dict[int, list[tuple[str, str]]]:
    """The (namespace, name) of every node seen within ``wait`` s in each of ``domains``
    (localhost only, as every process of the project), each domain from a context of its own."""
    nodes: dict[int, Node] = {}
    contexts: list[Context] = []
    dds_profile.use_profile()
    try:
        for d in domains:
            ctx = Context()
            rclpy.init(context=ctx, domain_id=d)
            contexts.append(ctx)
            nodes[d] = Node("weightlift_probe", context=ctx, start_parameter_services=False,
                            enable_rosout=False)
        def seen() -> dict[int, list[tuple[str, str]]]:
            return {d: sorted((s, n) for n, s in node.get_node_names_and_namespaces()
                              if n != "weightlift_probe") for d, node in nodes.items()}

        # discovery: the existing participants announce themselves every 250 ms
        # (config/fastdds.xml); a foreign one without that profile every 3 s - so look on while
        # the list still grows (at most 3 * wait in all)
        time.sleep(wait)
        last, end = seen(), time.monotonic() + 2 * wait
        while time.monotonic() < end:
            time.sleep(wait / 2)
            now = seen()
            if now == last:
                break
            last = now
        return last
    finally:
        for node in nodes.values():
            node.destroy_node()
        for ctx in contexts:
            rclpy.try_shutdown(context=ctx)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m weightlift_ros.nodes.presence",
                                 description="print, as JSON, the nodes seen in each domain")
    ap.add_argument("domains", type=int, nargs="+")
    ap.add_argument("--wait", type=float, default=1.5, help="s of discovery (default 1.5)")
    a = ap.parse_args(argv)
    seen = probe(a.domains, a.wait)
    print(json.dumps({str(d): [list(x) for x in v] for d, v in seen.items()}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
