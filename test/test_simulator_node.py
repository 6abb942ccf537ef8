"""The simulator node (``arm_simulator``) as a real process, driven from this test's rclpy node
playing the controller: parameter validation, command rejection, the realtime rate, the watchdog,
the latched protective stop, and lockstep's re-published sample 0 and determinism (bit for bit
the in-process Plant's samples for the same commands)."""

from __future__ import annotations

import math
import time
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from std_msgs.msg import String
from visualization_msgs.msg import MarkerArray

from test.conftest import Processes
from test.ros_graph_client import GraphClient
from weightlift_ros.model.world import World
from weightlift_ros.nodes import qos
from weightlift_ros.rosio import cdr, contract, frames
from weightlift_ros.rosio.urdf import robot_description
from weightlift_ros.sim.noise import SensorNoise
from weightlift_ros.sim.plant import Plant

# the arm's joints, as config/arm.yaml names them
JOINT_NAMES = World.load().arm.joint_names

pytestmark = [pytest.mark.ros]

WORLD = World.load()
DT = WORLD.arm.dt_ns
NODE = "arm_simulator"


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


def newest(client: GraphClient) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    msgs = client.wait_for(lambda: client.raw(contract.JOINT_STATES), 10, "a sample", 0.0002)
    reader = cdr.JointStateReader(JOINT_NAMES)
    stamp = reader.read(msgs[-1][1])
    return stamp, reader.q.copy(), reader.qd.copy(), reader.effort.copy()


def step(client: GraphClient, command: list[float] | bytes, after_ns: int) -> tuple[int, np.ndarray,
                                                                                    np.ndarray, np.ndarray]:
    """Lockstep: answer the newest sample with ``command``, return the sample it produced."""
    if isinstance(command, bytes):
        client.cmd_pub.publish(command)
    else:
        client.send_command(command)
    return client.wait_for(lambda: (s := newest(client))[0] > after_ns and s, 10,
                           "the next sample", interval=0.0002)


def status_with(client: GraphClient, cond: object, timeout: float = 5.0) -> dict[str, str]:
    """The first 1 Hz driver status (recorded from now on) for which ``cond(status)`` holds."""
    n0 = len(client.statuses())
    return client.wait_for(lambda: next((s for s in client.statuses()[n0:] if cond(s)),  # type: ignore[operator]
                                        None), timeout, "a matching driver status", 0.05)


def test_parameters_are_validated_and_rejections_keep_the_old_value(
        lockstep: GraphClient, processes: Processes) -> None:
    c = lockstep
    bad = {"payload_mass": 120.0, "noise_q_std": -0.5, "noise_qd_std": 2.0, "noise_seed": -1,
           "watchdog_timeout": 0.0, "marker_period": math.nan, "mode": "realtime",
           "arm_file": "other.yaml"}
    for name, value in bad.items():
        [(ok, reason)] = c.set_params(NODE, {name: value})
        assert not ok, name
        assert name in reason, (name, reason)
    [(ok, reason)] = c.set_params(NODE, {"payload_mass": 1})     # an int is not a double
    assert not ok
    assert c.get_params(NODE, bad) == {
        "payload_mass": 0.0, "noise_q_std": 0.0, "noise_qd_std": 0.0, "noise_seed": 0,
        "watchdog_timeout": 0.1, "marker_period": 0.1, "mode": "lockstep", "arm_file": "arm.yaml"}
    # A valid payload is accepted, but only takes effect at the next reset.
    assert c.set_params(NODE, {"payload_mass": 2.5}) == [(True, "")]
    assert c.get_params(NODE, ["payload_mass"]) == {"payload_mass": 2.5}
    assert status_with(c, lambda s: True)["payload_mass"] == "0"
    t0 = c.reset()
    assert status_with(c, lambda s: s["t0_ns"] == str(t0))["payload_mass"] == "2.5"
    assert processes.procs[0][1].poll() is None                  # alive throughout


def test_markers_reach_a_late_subscriber_with_the_arena(lockstep: GraphClient) -> None:
    got: list[MarkerArray] = []
    lockstep.node.create_subscription(MarkerArray, contract.MARKERS, got.append, qos.MARKERS_QOS)
    lockstep.wait_for(lambda: got, 10, "/arm/markers")
    arena = {m.text: m for m in got[0].markers if m.ns == "arena"}
    assert set(arena) == set(WORLD.arena.names)
    for name, (x0, x1, y0, y1) in zip(WORLD.arena.names, WORLD.arena.rects, strict=True):
        m = arena[name]
        # REP-103 world (rosio/frames.py): the core's (x, y) is (x, 0, y), z up
        assert m.header.frame_id == contract.WORLD_FRAME
        p = m.pose.position
        assert (p.x, p.y, p.z) == pytest.approx(frames.to_world((x0 + x1) / 2, (y0 + y1) / 2))
        assert (m.scale.x, m.scale.z) == pytest.approx((x1 - x0, y1 - y0))
    arm = next(m for m in got[0].markers if m.ns == "arm")
    # At rest at the start, hanging straight down from the shoulder: along world -z.
    assert [c for p in arm.points for c in (p.x, p.y, p.z)] == pytest.approx(
        [0, 0, 0, 0, 0, -1, 0, 0, -2, 0, 0, -3])


def test_robot_description_reaches_a_late_subscriber_and_follows_the_payload(
        lockstep: GraphClient) -> None:
    """/robot_description (transient local): the URDF of the simulated World with the payload
    applied; republished when a reset applies another payload, and only then."""
    got: list[String] = []
    lockstep.node.create_subscription(String, contract.ROBOT_DESCRIPTION, got.append,
                                      qos.ROBOT_DESCRIPTION_QOS)
    lockstep.wait_for(lambda: got, 10, "/robot_description")
    assert got[0].data == robot_description(WORLD, 0.0)
    assert lockstep.set_params(NODE, {"payload_mass": 2.5}) == [(True, "")]
    assert len(got) == 1                          # the parameter alone changes nothing
    lockstep.reset()
    lockstep.wait_for(lambda: len(got) == 2, 10, "the description with 2.5 kg")
    assert got[1].data == robot_description(WORLD, 2.5)
    payload = ET.fromstring(got[1].data).find(f"link[@name='{contract.PAYLOAD_FRAME}']")
    assert payload is not None and payload.find("inertial/mass").get("value") == "2.5"  # type: ignore[union-attr]
    lockstep.reset()                              # the same payload: nothing new
    t0 = lockstep.reset()
    status_with(lockstep, lambda s: s["t0_ns"] == str(t0))
    assert len(got) == 2


def test_bad_commands_are_rejected_counted_and_the_last_valid_one_held(
        lockstep: GraphClient, processes: Processes) -> None:
    c = lockstep
    t0 = c.reset()
    stamp = c.wait_for(lambda: (s := newest(c))[0] == t0 and s, 5, "sample 0")[0]
    sequence: list[tuple[list[float] | bytes, list[float]]] = [
        ([1.0, 2.0, 3.0], [1.0, 2.0, 3.0]),
        ([math.nan, 0.0, 0.0], [1.0, 2.0, 3.0]),           # non-finite: rejected, held
        ([4.0, 5.0], [1.0, 2.0, 3.0]),                     # wrong length: rejected, held
        ([math.inf, 0.0, 0.0], [1.0, 2.0, 3.0]),
        (b"\x00\x01\x00\x00\x07", [1.0, 2.0, 3.0]),        # undecodable bytes
        ([100.0, -100.0, 0.5], [50.0, -50.0, 0.5]),        # saturated at the arm's 50 Nm
    ]
    for command, effort in sequence:
        stamp, _, _, applied = step(c, command, stamp)
        np.testing.assert_array_equal(applied, effort, err_msg=str(command))
    assert stamp == t0 + len(sequence) * DT
    s = status_with(c, lambda s: s["rejected_commands"] == "4")
    assert s["commands"] == "2" and s["steps"] == str(len(sequence))
    assert "rejected command" in processes.log("simulator")
    assert processes.procs[0][1].poll() is None


def test_lockstep_republishes_sample_0_and_is_deterministic(lockstep: GraphClient) -> None:
    c = lockstep
    noise = (0.01, 0.02, 11)
    assert all(ok for ok, _ in c.set_params(NODE, {"payload_mass": 0.75, "noise_q_std": noise[0],
                                                   "noise_qd_std": noise[1],
                                                   "noise_seed": noise[2]}))
    rng = np.random.default_rng(3)
    commands = rng.uniform(-60, 60, size=(150, 3))
    runs = []
    for _ in range(2):
        c.clear()
        t0 = c.reset()
        # Nobody answers: sample 0 comes again every 5 ms, the same bytes.
        def copies(t0: int = t0) -> list[tuple[int, bytes]]:
            return [(t, b) for t, b in c.raw(contract.JOINT_STATES) if cdr.read_header_stamp(b) == t0]

        c.wait_for(lambda: len(copies()) >= 5, 5, "re-published sample 0")
        assert len({b for _, b in copies()}) == 1
        gaps = np.diff([t for t, _ in copies()]) * 1e-6
        # load only lengthens the gaps: a lower bound is the part that cannot flake
        assert np.median(gaps) >= 2.5
        stamp = t0
        rows = [newest(c)]
        for u in commands:
            rows.append(step(c, list(u), stamp))
            stamp = rows[-1][0]
        runs.append(rows)
    # The in-process Plant stepped with the same commands gives the same samples, bit for bit.
    plant = Plant(WORLD, 0.75, SensorNoise(*noise))
    expect = [(*plant.measured(), plant.applied.copy())]
    for u in commands:
        plant.apply(u)
        expect.append((*plant.measured(), plant.applied.copy()))
    for rows in runs:
        assert [r[0] - rows[0][0] for r in rows] == [k * DT for k in range(len(rows))]
        for (_, q, qd, eff), (eq, eqd, eeff) in zip(rows, expect, strict=True):
            np.testing.assert_array_equal(q, eq)
            np.testing.assert_array_equal(qd, eqd)
            np.testing.assert_array_equal(eff, eeff)
    assert runs[1][0][0] > runs[0][-1][0]         # sim time goes on across resets


def test_realtime_publishes_at_1khz_with_exact_sim_time_stamps(realtime: GraphClient) -> None:
    c = realtime
    time.sleep(0.5)
    c.clear()
    time.sleep(2.0)
    msgs = c.raw(contract.JOINT_STATES)
    reader = cdr.JointStateReader(JOINT_NAMES)
    stamps = np.array([reader.read(b) for _, b in msgs])
    wall = (msgs[-1][0] - msgs[0][0]) * 1e-9
    rate = (len(msgs) - 1) / wall
    # Loose: the machine is shared; bench/bench_ros.py measures the precise figures.
    assert 700 < rate < 1300, rate
    assert np.all(np.diff(stamps) == DT)           # no sample lost, sim time exact
    s = status_with(c, lambda s: True, timeout=3)
    assert s["mode"] == "realtime"
    assert 700 < float(s["achieved_rate_hz"]) < 1300, s
    assert float(s["period_mean_ms"]) == pytest.approx(1.0, rel=0.3), s


def test_realtime_holds_the_command_and_the_watchdog_zeroes_a_stale_one(realtime: GraphClient) -> None:
    c = realtime
    c.reset()

    def applied(value: list[float]) -> bool:
        return bool(np.any(np.all(c.samples().effort == value, axis=1)))

    c.clear()
    for _ in range(5):                              # a few commands, then silence
        c.send_command([1.5, 0.0, 0.0])
        time.sleep(0.005)
    c.wait_for(lambda: applied([1.5, 0.0, 0.0]), 2, "the held command", 0.05)
    c.wait_for(lambda: np.array_equal(newest(c)[3], [0.0, 0.0, 0.0]), 2, "the watchdog's zero torque")
    trips = c.wait_for(lambda: [s for s in c.statuses(contract.WATCHDOG_STATUS)
                                if s["_message"].startswith("watchdog")], 2, "the watchdog event")
    assert trips[0]["watchdog_trips"] == "1" and trips[0]["_level"] == "1"
    # Zero-order hold: between commands 20 ms apart (< 50 ms timeout) the torque never drops.
    c.clear()
    for _ in range(10):
        c.send_command([0.0, 2.0, 0.0])
        time.sleep(0.02)
    efforts = c.samples().effort
    first = int(np.argmax(efforts[:, 1] == 2.0))
    assert efforts[first:, 1].min() == 2.0 and len(efforts) - first > 100
    # Silence again: the second trip, and the watchdog holds zero torque.
    assert status_with(c, lambda s: s["watchdog_trips"] == "2")["watchdog_active"] == "true"


def test_a_joint_limit_latches_a_protective_stop_until_reset(realtime: GraphClient) -> None:
    c = realtime
    c.reset()
    push = [0.0, 50.0, 0.0]                          # the elbow alone, to its limit

    def pushed_until(cond: object, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while not cond():                            # type: ignore[operator]
            assert time.monotonic() < deadline, "timed out"
            c.send_command(push)
            time.sleep(0.01)

    pushed_until(lambda: c.events(), 10)
    [(event_stamp, event)] = c.events()
    assert event == "joint_limit"
    # Latched: the command keeps coming, the applied torque stays zero.
    pushed_until(lambda: newest(c)[0] > event_stamp + 200 * DT, 5)
    s = c.samples()
    after = s.stamps > event_stamp
    assert np.all(s.effort[after] == 0.0)
    # Before it, the push was applied (the 50 ms watchdog may zero a few samples when this test
    # process stalls under load, so only the applied values are checked, not their continuity).
    before = s.effort[s.stamps < event_stamp][-100:, 1]
    assert np.any(before == 50.0) and np.all((before == 50.0) | (before == 0.0))
    status = status_with(c, lambda s: s["protective_stop"] == "joint_limit")
    assert status["_level"] == "2" and status["_message"] == "protective stop: joint_limit"
    # the stop's own stable status, from the same array: ERROR while latched, counted
    latched = [s for s in c.statuses(contract.PROTECTIVE_STOP_STATUS) if "event" not in s][-1]
    assert latched["_level"] == "2" and latched["protective_stop"] == "joint_limit"
    assert latched["protective_stops"] == "1"
    # After the reset a command is applied again. A gentle one: the full push would reach the limit
    # a second time while this process waits up to a second for the next 1 Hz status under load.
    c.reset()
    c.clear()
    push = [0.0, 0.5, 0.0]
    pushed_until(lambda: np.array_equal(newest(c)[3], push), 2)
    assert status_with(c, lambda s: True)["protective_stop"] == ""
    assert c.events() == []


def _level(s: Any) -> int:
    return s.level[0] if isinstance(s.level, bytes) else int(s.level)


def test_statuses_have_stable_names_and_levels_for_the_aggregator(realtime: GraphClient) -> None:
    """Once a second all four named statuses, none with an ``event`` key; an event goes out at
    once under its part's name with the level that part then has in the periodic status."""
    c = realtime
    c.reset()
    for _ in range(5):                              # a few commands, then silence: a trip
        c.send_command([1.5, 0.0, 0.0])
        time.sleep(0.005)
    c.wait_for(lambda: [s for s in c.statuses(contract.WATCHDOG_STATUS)
                        if s["_message"].startswith("watchdog")], 3, "the watchdog event")
    n0 = len(c.diagnostics())
    periodic = c.wait_for(lambda: (a := [m for m in c.diagnostics()[n0:] if len(m.status) == 4])
                          and len(a) >= 2 and a, 10, "two status arrays after the trip", 0.05)
    for m in periodic:
        assert [s.name for s in m.status] == list(contract.DRIVER_STATUSES)
        assert all(s.hardware_id == contract.DRIVER_NODE for s in m.status)
        assert not contract.events_in(m.status)     # events are read once, from their own status
    parts = {s.name: s for s in periodic[-1].status}
    wd = {v.key: v.value for v in parts[contract.WATCHDOG_STATUS].values}
    assert _level(parts[contract.WATCHDOG_STATUS]) == 1 and wd["watchdog_active"] == "true"
    assert wd["watchdog_trips"] == "1"
    assert _level(parts[contract.PROTECTIVE_STOP_STATUS]) == 0
    assert parts[contract.PROTECTIVE_STOP_STATUS].message == "clear"
    rs = {v.key: v.value for v in parts[contract.RESET_STATUS].values}
    assert int(rs["resets"]) >= 1 and _level(parts[contract.RESET_STATUS]) == 0
    # every array that is not the periodic one is one event under a stable name
    events = [m.status for m in c.diagnostics() if len(m.status) != 4]
    assert events and all(len(st) == 1 and st[0].name in contract.DRIVER_STATUSES for st in events)
    assert {st[0].name for st in events} >= {contract.RESET_STATUS, contract.WATCHDOG_STATUS}
