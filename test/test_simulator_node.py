"""The simulator node (``arm_simulator``) as a real process, driven from this test's rclpy node
playing the controller. The driver's rules themselves - validation, saturation, the held command,
the watchdog, the protective stop, reset, the flow window, the counters - are the driver core's
and are tested in-process on a clock of ticks (test/test_driver_core.py). Here, what only a
process shows: autostart, the parameter services refusing a bad value and keeping the old one,
the markers and the robot description reaching a late subscriber, the re-published sample 0, the
status arrays on /diagnostics, and in each mode that the node publishes exactly what the core
computes for the same commands (every sample bit for bit)."""

from __future__ import annotations

import math
import time
import xml.etree.ElementTree as ET
from collections import deque
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from lifecycle_msgs.srv import GetState
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray, String
from visualization_msgs.msg import MarkerArray

from test.ros_graph_client import GraphClient
from test.support.driver import DT, JOINT_NAMES, WORLD, status_with, step
from test.support.procs import Processes
from weightlift_ros.driver.core import DriverCore
from weightlift_ros.driver.status import Status
from weightlift_ros.nodes import qos
from weightlift_ros.rosio import cdr, contract, frames
from weightlift_ros.rosio.urdf import robot_description
from weightlift_ros.sim.noise import SensorNoise

pytestmark = [pytest.mark.ros]

NODE = "arm_simulator"
STAMP = slice(4, 12)        # a serialized JointState's header stamp (after the encapsulation)


def start_sim(processes: Processes, ros_domain: int, *params: str) -> GraphClient:
    args = [a for p in params for a in ("-p", p)]
    processes.start_module("simulator", "weightlift_ros.nodes.simulator", "--ros-args", *args)
    client = GraphClient(ros_domain)
    client.wait_for(lambda: client.raw(contract.JOINT_STATES), 30, "the first sample")
    return client


@pytest.fixture
def lockstep(processes: Processes, ros_domain: int) -> Iterator[GraphClient]:
    client = start_sim(processes, ros_domain, "mode:=lockstep")
    yield client
    client.close()


@pytest.fixture
def realtime(processes: Processes, ros_domain: int) -> Iterator[GraphClient]:
    client = start_sim(processes, ros_domain, "mode:=realtime", "watchdog_timeout:=0.05")
    yield client
    client.close()


class Core:
    """The driver core in this process, fed the commands the node was fed, on a clock of ticks:
    what the node must have published (``samples``, serialized, and ``events``)."""

    def __init__(self, mode: str) -> None:
        self.now = 0
        self.inbox: deque[bytes] = deque()
        self.samples: list[bytes] = []
        self.events: list[Status] = []
        self.core = DriverCore(WORLD, mode, self, lambda: self.samples.append(
            self.core.sample.serialized()), self.events.append, lambda _t, _th: None,
            watchdog_ns=50_000_000, clock=lambda: self.now)

    def take(self, i: int) -> bytes | None:
        return self.inbox.popleft() if i == 0 and self.inbox else None


def same_but_stamp(node: list[bytes], core: list[bytes], offset_ns: int) -> None:
    """Every sample the same bytes but the stamp, which is the core's plus ``offset_ns``."""
    assert len(node) == len(core)
    for k, (a, b) in enumerate(zip(node, core, strict=True)):
        assert a[STAMP.stop:] == b[STAMP.stop:], f"sample {k}"
        assert cdr.read_header_stamp(a) == cdr.read_header_stamp(b) + offset_ns, f"sample {k}"


def get_state(c: GraphClient) -> str:
    res = c._call(GetState, contract.node_name(NODE, "get_state"), GetState.Request())
    return str(res.current_state.label)


def command_bytes(values: list[float]) -> bytes:
    return bytes(serialize_message(Float64MultiArray(data=[float(v) for v in values])))


def test_lockstep_node_serves_its_interfaces_and_publishes_what_the_core_computes(
        lockstep: GraphClient, processes: Processes) -> None:
    c = lockstep
    assert get_state(c) == "active"                  # autostart: configured and active

    # Markers and description reach a late subscriber (transient local).
    markers: list[MarkerArray] = []
    c.node.create_subscription(MarkerArray, contract.MARKERS, markers.append, qos.MARKERS_QOS)
    described: list[String] = []
    c.node.create_subscription(String, contract.ROBOT_DESCRIPTION, described.append,
                               qos.ROBOT_DESCRIPTION_QOS)
    c.wait_for(lambda: markers and described, 10, "/arm/markers and /robot_description")
    arena = {m.text: m for m in markers[0].markers if m.ns == "arena"}
    assert set(arena) == set(WORLD.arena.names)
    for name, (x0, x1, y0, y1) in zip(WORLD.arena.names, WORLD.arena.rects, strict=True):
        m = arena[name]
        # REP-103 world (rosio/frames.py): the core's (x, y) is (x, 0, y), z up
        assert m.header.frame_id == contract.WORLD_FRAME
        p = m.pose.position
        assert (p.x, p.y, p.z) == pytest.approx(frames.to_world((x0 + x1) / 2, (y0 + y1) / 2))
        assert (m.scale.x, m.scale.z) == pytest.approx((x1 - x0, y1 - y0))
    arm = next(m for m in markers[0].markers if m.ns == "arm")
    # At rest at the start, hanging straight down from the shoulder: along world -z.
    assert [v for p in arm.points for v in (p.x, p.y, p.z)] == pytest.approx(
        [0, 0, 0, 0, 0, -1, 0, 0, -2, 0, 0, -3])
    assert described[0].data == robot_description(WORLD, 0.0)

    # Parameters: a bad value is refused with its name, the old one kept.
    bad = {"payload_mass": 120.0, "noise_q_std": -0.5, "noise_qd_std": 2.0, "noise_seed": -1,
           "watchdog_timeout": 0.0, "marker_period": math.nan, "mode": "realtime",
           "arm_file": "other.yaml"}
    for name, value in bad.items():
        [(ok, reason)] = c.set_params(NODE, {name: value})
        assert not ok and name in reason, (name, reason)
    [(ok, reason)] = c.set_params(NODE, {"payload_mass": 1})     # an int is not a double
    assert not ok
    assert c.get_params(NODE, bad) == {
        "payload_mass": 0.0, "noise_q_std": 0.0, "noise_qd_std": 0.0, "noise_seed": 0,
        "watchdog_timeout": 0.1, "marker_period": 0.1, "mode": "lockstep", "arm_file": "arm.yaml"}
    # Valid ones are accepted and take effect at the next reset, which describes the new arm.
    payload, noise = 0.75, (0.01, 0.02, 11)
    assert all(ok for ok, _ in c.set_params(NODE, {"payload_mass": payload,
                                                   "noise_q_std": noise[0],
                                                   "noise_qd_std": noise[1],
                                                   "noise_seed": noise[2]}))
    assert status_with(c, lambda s: True)["payload_mass"] == "0"
    assert len(described) == 1                        # the parameter alone changes nothing
    c.clear()
    t0 = c.reset()
    c.wait_for(lambda: len(described) == 2, 10, "the description with 0.75 kg")
    assert described[1].data == robot_description(WORLD, payload)
    mass = ET.fromstring(described[1].data).find(f"link[@name='{contract.PAYLOAD_FRAME}']")
    assert mass is not None and mass.find("inertial/mass").get("value") == "0.75"  # type: ignore[union-attr]

    # Nobody answers yet: sample 0 comes again, the same bytes.
    def copies() -> list[bytes]:
        return [b for _, b in c.raw(contract.JOINT_STATES) if cdr.read_header_stamp(b) == t0]

    c.wait_for(lambda: len(copies()) >= 3, 5, "re-published sample 0")
    assert len(set(copies())) == 1

    # The same commands - valid, rejected and saturated ones - into the node and into the core.
    rng = np.random.default_rng(3)
    commands = [command_bytes([1.0, 2.0, 3.0]), command_bytes([math.nan, 0.0, 0.0]),
                command_bytes([4.0, 5.0]), b"\x00\x01\x00\x00\x07",
                command_bytes([100.0, -100.0, 0.5])]
    commands += [command_bytes(list(u)) for u in rng.uniform(-60, 60, size=(150, 3))]
    stamp = t0
    for b in commands:
        stamp = step(c, b, stamp)[0]
    s = status_with(c, lambda s: s["steps"] == str(len(commands)))
    node = [copies()[0]] + [b for _, b in c.raw(contract.JOINT_STATES)
                            if cdr.read_header_stamp(b) > t0]
    ref = Core("lockstep")
    ref.core.reset(payload, SensorNoise(*noise))
    ref.core.activate()
    for b in commands:
        ref.inbox.append(b)
        ref.core.lockstep_wake()
    same_but_stamp(node, ref.samples, t0)
    assert (s["rejected_commands"], s["commands"]) == (str(ref.core.rejected),
                                                       str(ref.core.commands)) == ("3", "152")
    assert "rejected command" in processes.log("simulator")

    # /clock is written only while read: a reader that joins the idle driver gets the newest
    # stamp at once (and again while it stays idle), then the stamp of every sample.
    ticks: list[int] = []
    def on_clock(m: Clock) -> None:
        ticks.append(m.clock.sec * 1_000_000_000 + m.clock.nanosec)

    c.node.create_subscription(Clock, contract.CLOCK, on_clock, qos.CLOCK_QOS)
    c.wait_for(lambda: ticks, 10, "/clock for a reader that joined an idle driver")
    assert set(ticks) == {stamp}
    for b in commands[:20]:
        stamp = step(c, b, stamp)[0]
    c.wait_for(lambda: ticks[-1] == stamp, 10, "/clock at the newest sample")
    assert ticks == sorted(ticks) and len(set(ticks)) > 10
    # Sim time goes on across resets: sample 0 of the next trial is one dt after the newest.
    t1 = c.reset()
    assert t1 == stamp + DT
    status_with(c, lambda s: s["t0_ns"] == str(t1))
    assert len(described) == 2                        # the same payload: described once
    assert processes.procs[0][1].poll() is None      # alive throughout


def test_realtime_node_publishes_what_the_core_computes(realtime: GraphClient) -> None:
    c = realtime
    t0 = c.reset()
    # A few commands (one rejected, one saturated), then silence until the watchdog zeroes.
    for values in ([1.5, 0.0, 0.0], [math.nan, 0.0, 0.0], [100.0, -100.0, 0.5], [0.0, 2.0, -1.0]):
        for _ in range(10):
            c.send_command(values)
            time.sleep(0.005)
    trip = c.wait_for(lambda: [s for s in c.statuses(contract.WATCHDOG_STATUS)
                               if s["_message"].startswith("watchdog")], 5, "the watchdog event")
    assert int(trip[0]["watchdog_trips"]) >= 1 and trip[0]["_level"] == "1"
    n0 = len(c.diagnostics())

    def tripped(m: Any) -> bool:
        return any(v.key == "watchdog_active" and v.value == "true"
                   for p in m.status if p.name == contract.WATCHDOG_STATUS for v in p.values)

    # A command of the bursts above delivered late (a loaded machine) re-arms the watchdog until
    # it trips again: the array looked at is one sent while it holds the torque at zero.
    periodic = c.wait_for(lambda: (a := [m for m in c.diagnostics()[n0:]
                                         if len(m.status) == 4 and tripped(m)]) and a, 10,
                          "a status array while the watchdog holds", 0.05)
    # The rate over 3 s of receptions: a stall of a few 100 ms and the burst that catches up
    # after it (a loaded machine) move it by a tenth, where over 1 s they moved it by a third.
    msgs = c.wait_for(lambda: (m := c.raw(contract.JOINT_STATES)) and m[-1][0] - m[0][0] >= 3e9
                      and m, 20, "3 s of samples", 0.05)
    node = [b for _, b in msgs if cdr.read_header_stamp(b) >= t0]
    stamps = np.array([cdr.read_header_stamp(b) for b in node])
    assert stamps[0] == t0 and np.all(np.diff(stamps) == DT)   # no sample lost, sim time exact
    # Loose: the machine is shared; bench/bench_ros.py measures the precise figures.
    wall = (msgs[-1][0] - msgs[0][0]) * 1e-9
    assert 700 < (len(msgs) - 1) / wall < 1300
    # The core ticked once per sample with the torque the node applied gives the same samples:
    # the same arm, saturation and stamps (when each command reached the node is its clock's).
    reader = cdr.JointStateReader(JOINT_NAMES)
    ref = Core("realtime")
    ref.core.reset(0.0, None)
    ref.core.activate()
    ref.core.start_ticks()
    writer = cdr.CommandWriter()
    for b in node[1:]:
        reader.read(b)
        writer.data[:] = reader.effort
        ref.inbox.append(writer.serialized())
        ref.now = ref.core.deadline
        assert ref.core.until_deadline() == 0
        ref.core.tick()
    same_but_stamp(node, ref.samples, t0)
    assert np.any(np.all(c.samples().effort == [50.0, -50.0, 0.5], axis=1))  # saturated
    assert np.array_equal(reader.effort, [0.0, 0.0, 0.0])     # the watchdog's zero torque
    # The 1 Hz array: the four stable names, none with an event key; the watchdog WARN.
    parts = {s.name: s for s in periodic[-1].status}
    assert list(parts) == list(contract.DRIVER_STATUSES)
    assert not contract.events_in(periodic[-1].status)
    wd = {v.key: v.value for v in parts[contract.WATCHDOG_STATUS].values}
    assert wd["watchdog_active"] == "true" and int(wd["watchdog_trips"]) >= 1
    driver = {v.key: v.value for v in parts[contract.DRIVER_STATUS].values}
    assert driver["mode"] == "realtime" and int(driver["rejected_commands"]) >= 1
    assert 700 < float(driver["achieved_rate_hz"]) < 1300
    # every array that is not the periodic one is one event under a stable name
    events = [m.status for m in c.diagnostics() if len(m.status) != 4]
    assert events and all(len(st) == 1 and st[0].name in contract.DRIVER_STATUSES for st in events)
    assert {st[0].name for st in events} >= {contract.RESET_STATUS, contract.WATCHDOG_STATUS}
