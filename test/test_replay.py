"""``replay``: a bag's topics published with their recorded timing and /clock; ``--verify``
re-drives a real lockstep simulator process with the recorded commands."""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from test.support.messages import CUSTOM, WORLD, synthetic_messages
from weightlift_ros.engine.imitation import imitation_program
from weightlift_ros.nodes import qos
from weightlift_ros.rosio import bag_writer, contract, typestore
from weightlift_ros.sim.geometry import joint_points

pytestmark = pytest.mark.ros

REPLAY = [sys.executable, "-c", "import sys; from weightlift_ros.nodes.replay import main; sys.exit(main())"]


@pytest.fixture(scope="module")
def lockstep_bag(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Any]:
    """A lockstep trial bag made from the in-process trial at 0.5 kg (payload in custom_data)."""
    msgs, _, tr = synthetic_messages(imitation_program(WORLD), 0.5)
    path = bag_writer.write_bag(tmp_path_factory.mktemp("replay") / "trial_00000", msgs, custom_data=CUSTOM)
    return path, tr


def _run(env: dict[str, str], *args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*REPLAY, *args], env=env, capture_output=True, text=True, timeout=timeout)


def test_replay_publishes_with_timing_and_clock(lockstep_bag: tuple[Path, Any],
                                                ros_env: dict[str, str]) -> None:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from visualization_msgs.msg import MarkerArray


    path, tr = lockstep_bag
    rclpy.init()
    got: list[int] = []
    clock: list[int] = []
    markers: list[Any] = []
    t_first: list[float] = []
    try:
        node = rclpy.create_node("replay_probe")
        def on_state(m: Any) -> None:
            if not t_first:
                t_first.append(time.monotonic())
            got.append(typestore.stamp_ns(m.header.stamp))

        def on_clock(m: Any) -> None:
            clock.append(typestore.stamp_ns(m.clock))

        deep = QoSProfile(depth=20000, reliability=qos.JOINT_STATES_QOS.reliability)
        node.create_subscription(JointState, contract.JOINT_STATES, on_state, deep)
        node.create_subscription(Clock, "/clock", on_clock, qos.CLOCK_QOS)
        # Deeper than the publisher's history of one: every marker array that arrives is kept.
        node.create_subscription(MarkerArray, contract.MARKERS, markers.append,
                                 QoSProfile(depth=1000, reliability=qos.MARKERS_QOS.reliability))
        ex = SingleThreadedExecutor()
        ex.add_node(node)
        spin = threading.Thread(target=ex.spin, daemon=True)
        spin.start()
        rate = 2.0
        t0 = time.monotonic()
        r = _run(ros_env, str(path), "--rate", str(rate), "--json", "--wait-for-subscribers", "30")
        t_end = time.monotonic()
        # the replay exits once every sample is acknowledged, i.e. in this reader's queue; the
        # executor may still be working through it (a loaded machine: 50 samples after 0.3 s)
        deadline = time.monotonic() + 30.0
        while len(got) < len(tr.t) + 2 and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.3)                 # and anything past them (none is expected)
        ex.shutdown(timeout_sec=1.0)
        spin.join(2.0)
        node.destroy_node()
    finally:
        rclpy.shutdown()
    assert r.returncode == 0, r.stderr
    counts = json.loads(r.stdout)
    n = len(tr.t)
    assert counts[contract.JOINT_STATES] == n + 2 and counts[contract.COMMANDS] == n - 1
    # every sample, in order (the re-sent sample 0 included), none lost
    assert got[:3] == [got[0]] * 3 and got[2:] == sorted(set(got))
    assert len(got) == n + 2
    # /clock walks the recorded times; the playback took the recorded duration / rate
    assert clock and clock == sorted(clock) and clock[-1] == got[-1]
    recorded = (n - 1) * WORLD.arm.dt
    assert t_first and recorded / rate * 0.8 < t_end - t_first[0] < recorded / rate + 5.0
    assert t_end - t0 >= recorded / rate
    # /arm/markers drawn from the recorded samples: every 0.1 s of sample time and the last one,
    # the arm where the trial put it, the payload the bag records, the arena of the simulator.
    span = got[-1] - got[0]
    assert counts[contract.MARKERS] == span // 100_000_000 + 1 + (span % 100_000_000 > 0)
    # The publisher keeps one (a late subscriber gets the newest pose), so a quickly superseded
    # array may be skipped under load; the final pose always arrives.
    assert counts[contract.MARKERS] - 2 <= len(markers) <= counts[contract.MARKERS]
    stamps = [typestore.stamp_ns(m.markers[0].header.stamp) for m in markers]
    assert stamps[0] == got[0] and stamps[-1] == got[-1]
    assert all(b - a >= 100_000_000 for a, b in itertools.pairwise(stamps[:-1]))
    for m, stamp in zip(markers, stamps, strict=True):
        k = (stamp - got[0]) // WORLD.arm.dt_ns
        x1, y1, x2, y2, x3, y3 = joint_points(WORLD.arm.packed(), tr.q[k])
        arm = next(a for a in m.markers if a.ns == "arm")
        # in the REP-103 world frame: the core's (x, y) is (x, 0, y)
        assert [c for p in arm.points for c in (p.x, p.y, p.z)] == pytest.approx(
            [0, 0, 0, x1, 0, y1, x2, 0, y2, x3, 0, y3], abs=1e-12)
        payload = next(a for a in m.markers if a.ns == "payload")
        tip = payload.pose.position
        assert (tip.x, tip.y, tip.z) == pytest.approx((x3, 0, y3), abs=1e-12)
        assert payload.scale.x == pytest.approx(0.06 + 0.04 * 0.5 ** 0.5)
        assert {a.text for a in m.markers if a.ns == "arena"} == set(WORLD.arena.names)


def test_verify_reproduces_a_lockstep_bag(lockstep_bag: tuple[Path, Any], ros_env: dict[str, str]) -> None:
    path, tr = lockstep_bag
    r = _run(ros_env, str(path), "--verify", "--json")
    assert r.returncode == 0, r.stdout + r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["steps"] == len(tr.t) - 1
    assert out["max_deviation"] <= 1e-12 and out["ok"] is True


def test_verify_notices_another_trajectory(lockstep_bag: tuple[Path, Any], ros_env: dict[str, str],
                                           tmp_path: Path) -> None:
    """The same commands at another payload (the bag claims 0 kg; they were computed at 0.5 kg)
    do not reproduce the recorded samples."""
    msgs, _, _ = synthetic_messages(imitation_program(WORLD), 0.5)
    wrong = bag_writer.write_bag(tmp_path / "trial_00000", msgs,
                          custom_data={**CUSTOM, "weightlift_ros.payload": "0.0"})
    r = _run(ros_env, str(wrong), "--verify", "--json")
    assert r.returncode == 1, r.stdout + r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["max_deviation"] > 1e-3 and out["ok"] is False


def test_verify_refuses_a_realtime_bag(lockstep_bag: tuple[Path, Any], ros_env: dict[str, str],
                                       tmp_path: Path) -> None:
    msgs, _, _ = synthetic_messages(imitation_program(WORLD), 0.0)
    rt = bag_writer.write_bag(tmp_path / "trial_00000", msgs,
                       custom_data={**CUSTOM, "weightlift_ros.mode": '"realtime"'})
    r = _run(ros_env, str(rt), "--verify", "--no-spawn", "--timeout", "5")
    assert r.returncode == 2
    assert "lockstep" in r.stderr
    r = _run(ros_env, str(tmp_path / "nothing"))
    assert r.returncode == 2 and "BAG" in r.stderr
    r = _run(ros_env, str(rt), "--arm-file", "no_such_arm.yaml")
    assert r.returncode == 2 and "--arm-file" in r.stderr and "no_such_arm.yaml" in r.stderr
    r = _run(ros_env, str(rt), "--marker-period", "0")
    assert r.returncode == 2 and "--marker-period" in r.stderr
