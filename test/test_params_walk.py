"""Every declared parameter of every node says what a set does (issue 19, item 6): read at start
only, it is read-only, so `ros2 param set` refuses it with a reason and nothing changes; read again
while the node runs, its description (`ros2 param describe`) says when a new value takes effect,
and a valid new value is taken.

The nodes run as real processes, each in a namespace of its own (the drivers would otherwise see
each other as a second driver); the test walks them through rclpy's parameter services, as
`ros2 param list/describe/set` does."""

from __future__ import annotations

import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import rclpy
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient

from test.support.procs import Processes
from weightlift_ros.nodes.learner_params import LIVE
from weightlift_ros.rosio import bag_writer, contract

pytestmark = [pytest.mark.ros, pytest.mark.slow]

BIN = Path(sys.executable).parent
# executable -> (node name, the arguments it needs to stay up without the rest of the graph)
NODES: dict[str, tuple[str, list[str]]] = {
    "simulator": (contract.DRIVER_NODE, ["-p", "mode:=lockstep"]),      # idle until commanded
    "mujoco_driver": (contract.DRIVER_NODE, ["-p", "mode:=lockstep"]),
    "driver_adapter": (contract.DRIVER_NODE, []),
    "controller": (contract.CONTROLLER_NODE, []),
    "learner": (contract.LEARNER_NODE, ["-p", "startup_timeout:=3600.0"]),
    "view": ("view", ["-p", "port:=0"]),
    "replay": (contract.REPLAY_NODE, []),
}
# rclpy's own parameters, on every node: what rclpy does with a new value is rclpy's
RCLPY_OWN = {"use_sim_time", "start_type_description_service"}
# The simulator's descriptions that do not yet say when a value takes effect (nodes/simulator.py
# is being rewritten elsewhere; each is taken while the node runs): the walk holds exactly these.
TAKES_EFFECT = "takes effect"


def plain(msg: Any) -> Any:
    """A parameter value message as Python (an array as a list)."""
    v = parameter_value_to_python(msg)
    return v if isinstance(v, (bool, int, float, str)) else list(v)


def another(value: Any, d: ParameterDescriptor) -> Any:
    """A valid value different from ``value`` (inside the descriptor's range): a small step, so a
    program the controller validates as a whole stays valid."""
    if isinstance(value, bool):
        return not value
    if isinstance(value, int):
        r = d.integer_range[0] if d.integer_range else None
        return value + 1 if r is None or value + 1 <= r.to_value else value - 1
    if isinstance(value, float):
        r = d.floating_point_range[0] if d.floating_point_range else None
        step = (r.to_value - r.from_value) * 1e-3 if r else 1e-3
        return value + step if r is None or value + step <= r.to_value else value - step
    if isinstance(value, str):
        return value + "_other"
    if isinstance(value, list) and value and isinstance(value[0], float):
        return [v + 1e-3 if abs(v) < 1e6 else v for v in value]
    raise AssertionError(f"no other value for {value!r}")


class Walker:
    """An rclpy context of the test process's own, spun in a thread."""

    def __init__(self) -> None:
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("param_walk", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def client(self, fqn: str) -> AsyncParameterClient:
        c = AsyncParameterClient(self.node, fqn)
        assert c.wait_for_services(timeout_sec=120.0), f"{fqn}: no parameter services"
        return c

    @staticmethod
    def result(future: Any) -> Any:
        done = threading.Event()
        future.add_done_callback(lambda _f: done.set())
        assert done.wait(60.0), "no answer from a parameter service"
        return future.result()

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=2.0)
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


@pytest.fixture
def walker() -> Iterator[Walker]:
    w = Walker()
    try:
        yield w
    finally:
        w.close()


def small_bag(folder: Path) -> Path:
    """A bag for replay to hold (it waits for a subscriber that never comes)."""
    from rclpy.serialization import serialize_message
    from std_msgs.msg import Header
    return bag_writer.write_bag(folder / "trial_00000", [(contract.TRIAL_START, 1, bytes(
        serialize_message(Header())))], (contract.TRIAL_START,))


def start(processes: Processes, exe: str, ns: str, tmp: Path) -> None:
    ros = ["--ros-args", "-r", f"__ns:=/{ns}", *NODES[exe][1]]
    if exe == "view":
        processes.start(exe, [sys.executable, "-m", "weightlift_ros.nodes.view", *ros])
    elif exe == "replay":
        processes.start(exe, [str(BIN / exe), str(small_bag(tmp)), "--wait-for-subscribers",
                              "3600", "--no-markers", *ros])
    elif exe == "learner":
        processes.start(exe, [str(BIN / exe), *ros, "-p", f"output_dir:={tmp / 'bags'}"])
    else:
        processes.start(exe, [str(BIN / exe), *ros])


def walk(w: Walker, fqn: str) -> dict[str, tuple[ParameterDescriptor, str]]:
    """Each parameter of ``fqn``: its descriptor and what a set of another valid value did."""
    c = w.client(fqn)
    names = sorted(w.result(c.list_parameters()).result.names)
    assert names, fqn
    descs = w.result(c.describe_parameters(names)).descriptors
    values = [Parameter(n, value=plain(v))
              for n, v in zip(names, w.result(c.get_parameters(names)).values, strict=True)]
    out = {}
    for p, d in zip(values, descs, strict=True):
        assert d.name == p.name
        new = another(p.value, d)
        res = w.result(c.set_parameters([Parameter(p.name, value=new)])).results[0]
        now = plain(w.result(c.get_parameters([p.name])).values[0])
        if res.successful:
            assert now == new, (fqn, p.name, now, new)
            # put it back: the node stays as it started for the next parameter
            back = w.result(c.set_parameters([Parameter(p.name, value=p.value)])).results[0]
            assert back.successful, (fqn, p.name, back.reason)
            out[p.name] = (d, "taken")
        else:
            assert res.reason, (fqn, p.name)              # refused with a reason
            assert now == p.value, (fqn, p.name)          # and nothing changed
            out[p.name] = (d, f"refused: {res.reason}")
    return out


def test_every_parameter_of_every_node_says_what_a_set_does(
        processes: Processes, walker: Walker, tmp_path: Path) -> None:
    for exe in NODES:
        (tmp_path / exe).mkdir()
        start(processes, exe, f"pw_{exe}", tmp_path / exe)
    report = []
    for exe, (node, _) in NODES.items():
        fqn = f"/pw_{exe}/{node}"
        try:
            found = walk(walker, fqn)
        except AssertionError:
            print(processes.log(exe)[-3000:])
            raise
        undocumented = set()
        for name, (d, did) in found.items():
            report.append(f"{fqn} {name}: {'read-only' if d.read_only else 'live'}, {did}")
            if d.read_only:
                # ros2 param set answers with this reason; describe shows read_only: true
                assert did.startswith("refused:") and "read-only" in did, (fqn, name, did)
            elif name not in RCLPY_OWN:
                if TAKES_EFFECT not in d.description:
                    undocumented.add(name)
                # a live parameter takes a valid value (the small step of another() keeps the
                # controller's program one it can run)
                assert did == "taken", (fqn, name, did)
        assert not undocumented, (fqn, sorted(undocumented))
        if exe == "learner":
            live = {n for n, (d, _) in found.items() if not d.read_only} - RCLPY_OWN
            assert live == set(LIVE), sorted(live)
            # issue 19's two: refused now, with the reason ros2 param set prints
            for name in ("output_dir", "seed"):
                assert found[name][0].read_only and "read-only" in found[name][1]
        if exe in ("view", "replay"):
            assert {n for n, (d, _) in found.items() if not d.read_only} <= RCLPY_OWN
        assert all(d.type != ParameterType.PARAMETER_NOT_SET for d, _ in found.values())
    print("\n".join(report))
