"""``replay BAG``: publish a trial bag's topics with their recorded timing, and ``/clock`` from the
recorded times (for Foxglove / RViz, like ``ros2 bag play --clock``). The messages go out as the
recorded CDR bytes, each topic with the QoS the bag records for it. Markers are not recorded, so
``/arm/markers`` is drawn from the recorded ``/joint_states`` (every ``--marker-period`` of sample
time, with the trial's payload) by the simulator's own marker code, and RViz or Foxglove can show
the arm moving from the bag alone.

``replay BAG --view`` also plays the bag through the live view for Foxglove
(:mod:`weightlift_ros.rosio.foxglove_scene`, on 127.0.0.1 ``--view-port``) from the same loop, so
its messages keep replay's timing; it serves the last picture until Ctrl-C.

``replay BAG --verify`` re-drives the simulator in lockstep with the recorded commands and reports
the largest deviation of the re-simulated samples from the recorded ones (0 for a lockstep bag: the
simulator steps through the same arithmetic). It starts its own lockstep ``simulator`` process in
the current ROS domain (``--no-spawn``: use a running one, which must be in lockstep mode and not
be driven by anything else). It sets the trial's payload and noise (from the bag's ``custom_data``)
through the driver's standard parameter services, resets it, then answers each re-simulated sample
with the next recorded command.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import json
import os
import queue
import signal
import sys
import threading
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import rclpy
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from visualization_msgs.msg import MarkerArray

from weightlift_ros.model.config import load_parameters
from weightlift_ros.model.errors import ConfigError
from weightlift_ros.model.units import VIEW_PORT_RANGE, range_error
from weightlift_ros.model.world import World
from weightlift_ros.nodes import dds_profile, qos
from weightlift_ros.nodes.clients import Caller, DriverClient
from weightlift_ros.nodes.errors import CallError, ReplayError
from weightlift_ros.nodes.markers import ArmMarkers
from weightlift_ros.rosio import bag_reader, cdr, contract, errors, stream, typestore
from weightlift_ros.rosio import foxglove_scene as fs
from weightlift_ros.run import processes
from weightlift_ros.run.exit_codes import ExitCode
from weightlift_ros.sim.noise import SensorNoise


def msg_class(msgtype: str) -> Any:
    pkg, _, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


def qos_of(bag: bag_reader.Bag, topic: str) -> QoSProfile:
    """The QoS the bag recorded for ``topic`` (rosbag2 v9 names)."""
    for t in bag.info["topics_with_message_count"]:
        meta = t["topic_metadata"]
        if meta["name"] == topic and meta.get("offered_qos_profiles"):
            q = meta["offered_qos_profiles"][0]
            reliable = q.get("reliability") != "best_effort"
            depth = max(1, int(q.get("depth", 10)))
            return QoSProfile(
                # A deeper writer history than recorded: a reliable reader that fell behind
                # during a kHz burst is repaired from it instead of losing samples. Depth does
                # not affect QoS compatibility.
                history=HistoryPolicy.KEEP_LAST, depth=max(depth, 2000) if reliable else depth,
                reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                durability=(DurabilityPolicy.TRANSIENT_LOCAL if q.get("durability") == "transient_local"
                            else DurabilityPolicy.VOLATILE))
    return QoSProfile(depth=10)


# --- playing ------------------------------------------------------------------------------------
class MarkerTrack:
    """``/arm/markers`` drawn from the bag's ``/joint_states``, for a bag without them: the arm
    at the recorded q every ``period_ns`` of sample time and at the last sample, with the trial's
    payload, from the same geometry the simulator draws."""

    def __init__(self, node: Node, world: World, payload: float, period_ns: int) -> None:
        self.pub = node.create_publisher(MarkerArray, contract.relative(contract.MARKERS), qos.MARKERS_QOS)
        self.markers = ArmMarkers(world)
        self.payload = payload
        self.period_ns = period_ns
        self.reader = cdr.JointStateReader(world.arm.joint_names)
        self.last_ns: int | None = None
        self.pending: bytes | None = None
        self.count = 0

    def sample(self, data: bytes) -> None:
        stamp = self.reader.read(data)
        if self.last_ns is None or stamp - self.last_ns >= self.period_ns:
            self._publish(stamp)
            self.pending = None
        else:
            self.pending = data

    def finish(self) -> None:
        """The final pose, so that a late subscriber (transient local) sees where the trial ended."""
        if self.pending is not None:
            self._publish(self.reader.read(self.pending))
            self.pending = None

    def _publish(self, stamp: int) -> None:
        self.pub.publish(self.markers.message(self.reader.q, self.payload, stamp))
        self.last_ns = stamp
        self.count += 1


def play(node: Node, bag: bag_reader.Bag, rate: float, clock: bool, topics: Sequence[str] | None,
         stop: threading.Event, wait_for_subscribers: float = 0.0,
         markers: MarkerTrack | None = None, view: fs.BagFeed | None = None) -> dict[str, int]:
    """Publish every message at its recorded time, scaled by ``rate``, and hand the live view's
    topics to ``view``; returns counts per topic (``/arm/markers`` included when ``markers``
    draws them)."""
    types = bag.topics
    wanted = [t for t in types if topics is None or t in topics]
    classes: dict[str, Any] = {}
    for t in wanted:
        try:
            classes[t] = msg_class(types[t])
        except ImportError:
            pass        # tf2_msgs: not among the PyPI wheels (a ROS install has it)
    unplayable = [t for t in wanted if t not in classes]
    if unplayable:
        node.get_logger().warning(
            f"not played: {', '.join(unplayable)} (no Python messages of "
            f"{', '.join(sorted({types[t] for t in unplayable}))} here; a ROS install has them)")
    wanted = [t for t in wanted if t in classes]
    # in the replay node's namespace: a bag names its topics canonically (docs/bags.md)
    pubs = {t: node.create_publisher(classes[t], t.lstrip("/"), qos_of(bag, t)) for t in wanted}
    clock_pub = (node.create_publisher(Clock, contract.relative(contract.CLOCK), qos.CLOCK_QOS)
                 if clock else None)
    if markers is not None and contract.JOINT_STATES not in types:
        markers = None
    read = [*wanted, contract.JOINT_STATES] if markers and contract.JOINT_STATES not in wanted else wanted
    if view is not None:
        read = [*read, *(t for t in view.topics if t not in read)]
    msgs = sorted(bag.messages(read), key=lambda m: m.log_time_ns)
    counts = dict.fromkeys(wanted, 0)
    if not msgs:
        return counts
    # Let subscribers match before the first message (volatile topics are not re-sent).
    deadline = time.monotonic() + wait_for_subscribers
    listened = [*pubs.values(), *([markers.pub] if markers else [])]
    while (time.monotonic() < deadline and not stop.is_set()
           and not any(p.get_subscription_count() for p in listened)
           and not (view is not None and view.view.subscribed.is_set())):
        time.sleep(0.05)
    time.sleep(0.5)
    first = msgs[0].log_time_ns
    start = time.monotonic()
    last_clock = None
    for m in msgs:
        if stop.is_set():
            break
        due = start + (m.log_time_ns - first) * 1e-9 / rate
        delay = due - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        if clock_pub is not None and m.log_time_ns != last_clock:
            c = Clock()
            c.clock.sec, c.clock.nanosec = divmod(m.log_time_ns, 1_000_000_000)
            clock_pub.publish(c)
            last_clock = m.log_time_ns
        if m.topic in pubs:
            pubs[m.topic].publish(m.data)
            counts[m.topic] += 1
        if markers is not None and m.topic == contract.JOINT_STATES:
            markers.sample(m.data)
        if view is not None and m.topic in view.topics:
            view(m.topic, bytes(m.data), m.log_time_ns)
    if markers is not None:
        markers.finish()
        counts[contract.MARKERS] = markers.count
    # The last messages reach reliable readers before the node goes away.
    for p in listened:
        p.wait_for_all_acked(Duration(seconds=2))
    return counts


# --- verifying ----------------------------------------------------------------------------------
class Verifier:
    def __init__(self, node: Node, timeout: float) -> None:
        self.node = node
        self.timeout = timeout
        self.samples: queue.Queue[tuple[int, np.ndarray, np.ndarray, np.ndarray]] = queue.Queue()
        node.create_subscription(JointState, contract.relative(contract.JOINT_STATES), self._on_state,
                                 qos.profile(contract.JOINT_STATES, 10000))
        self.commands = node.create_publisher(Float64MultiArray, contract.relative(contract.COMMANDS),
                                              qos.COMMANDS_QOS)
        self.caller = Caller(node, timeout)
        self.driver = DriverClient(node, self.caller)

    def _on_state(self, m: JointState) -> None:
        self.samples.put((typestore.stamp_ns(m.header.stamp), np.array(m.position),
                          np.array(m.velocity), np.array(m.effort)))

    def next_sample(self, after_ns: int) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
        deadline = time.monotonic() + self.timeout
        while True:
            try:
                s = self.samples.get(timeout=max(0.01, deadline - time.monotonic()))
            except queue.Empty:
                raise ReplayError(f"no sample after {after_ns} ns within {self.timeout:g} s "
                                  f"(is a lockstep simulator running?)") from None
            if s[0] > after_ns:
                return s

    def run(self, bag: bag_reader.Bag) -> dict[str, Any]:
        info = contract.BagInfo.from_custom_data(bag.custom_data)
        if info.mode not in (None, "lockstep", contract.UNKNOWN_MODE):
            raise ReplayError(f"{bag.path}: recorded in {info.mode} mode; --verify needs a lockstep "
                              f"bag (one command per sample)")
        missing = [t for t in (contract.JOINT_STATES, contract.COMMANDS, contract.TRIAL_START)
                   if t not in bag.topics]
        if missing:
            raise ReplayError(f"{bag.path}: --verify needs {', '.join(missing)} in the bag")
        ts = stream.TrialStream(not_before_ns=info.not_before_ns or 0)
        cmds: list[bytes] = []
        for m in bag.messages((contract.JOINT_STATES, contract.COMMANDS, contract.TRIAL_START)):
            if m.topic == contract.COMMANDS:
                cmds.append(m.data)
            else:
                ts.add(m.topic, m.data)
        stamps, q, qd, eff = ts.arrays()
        if ts.t0_ns is None:
            raise ReplayError(f"{bag.path}: no trial start recorded")
        j0 = int(np.searchsorted(stamps, ts.t0_ns))
        if j0 >= len(stamps) or stamps[j0] != ts.t0_ns:
            raise ReplayError(f"{bag.path}: the start sample {ts.t0_ns} ns is not in the bag")
        try:
            self.caller.wait_for_services(self.driver.services, self.timeout,
                                          lambda _c: " (is a simulator running?)")
            self.driver.configure(info.payload or 0.0, SensorNoise(
                info.noise_q_std or 0.0, info.noise_qd_std or 0.0, info.noise_seed or 0))
            while not self.samples.empty():
                self.samples.get_nowait()
            t0 = self.driver.reset()
        except CallError as e:
            raise ReplayError(str(e)) from None
        s = self.next_sample(t0 - 1)
        dev = {"q": 0.0, "qd": 0.0, "effort": 0.0}

        def compare(sample: tuple[int, np.ndarray, np.ndarray, np.ndarray], j: int) -> None:
            dev["q"] = max(dev["q"], float(np.max(np.abs(sample[1] - q[j]))))
            dev["qd"] = max(dev["qd"], float(np.max(np.abs(sample[2] - qd[j]))))
            dev["effort"] = max(dev["effort"], float(np.max(np.abs(sample[3] - eff[j]))))

        compare(s, j0)
        steps = min(len(cmds), len(stamps) - 1 - j0)
        for k in range(steps):
            self.commands.publish(cmds[k])
            s = self.next_sample(s[0])
            compare(s, j0 + k + 1)
        return {"bag": str(bag.path), "steps": steps, "max_deviation": max(dev.values()),
                "max_deviation_q": dev["q"], "max_deviation_qd": dev["qd"],
                "max_deviation_effort": dev["effort"]}


def spawn_simulator(env: dict[str, str]) -> processes.Child:
    """A lockstep simulator of its own for ``--verify``, its output discarded."""
    argv = [sys.executable, "-c",
            "import sys; from weightlift_ros.nodes.simulator import main; sys.exit(main())",
            "--ros-args", "-p", "mode:=lockstep"]
    return processes.start("simulator", argv, env=env)


def start_view(world: World, port: int | None, marker_period_ns: int | None) -> fs.View:
    """The live view of ``replay --view`` (config/nodes.yaml's view section), drawing
    ``/arm/markers`` every ``marker_period_ns`` as replay does for a bag without them (None: the
    bag's own play); says where it serves (stderr: stdout is the result, ``--json``)."""
    p = load_parameters("nodes.yaml", "view")
    draw = None if marker_period_ns is None else (ArmMarkers(world).serialized, marker_period_ns)
    try:
        view = fs.View(world, int(p["port"] if port is None else port), float(p["rate_hz"]), draw)
    except RuntimeError as e:       # the port is taken
        raise ReplayError(f"--view-port: {e}") from None
    print(f"replay: view: serving {view.url} (open Foxglove, connect to ws://localhost:{view.port})",
          file=sys.stderr, flush=True)
    return view


def parse_args(argv: Sequence[str]) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="replay", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("bag", metavar="BAG", help="a trial bag folder")
    ap.add_argument("--rate", type=float, default=1.0, help="playback speed factor (default 1)")
    ap.add_argument("--no-clock", action="store_true", help="do not publish /clock")
    ap.add_argument("--topics", nargs="+", default=None, help="only these topics")
    ap.add_argument("--wait-for-subscribers", type=float,
                    default=0.0, metavar="S",
                    help="wait up to S s for a subscriber before playing")
    ap.add_argument("--no-markers", action="store_true",
                    help="do not draw /arm/markers from the recorded joint states")
    ap.add_argument("--marker-period", type=float, default=0.1,
                    metavar="S", help="s of sample time between /arm/markers (default 0.1)")
    ap.add_argument("--arm-file", default="arm.yaml",
                    help="arm model the markers are drawn with (as the simulator's arm_file)")
    ap.add_argument("--arena-file", default="arena.yaml",
                    help="arena the markers are drawn with (as the simulator's arena_file)")
    ap.add_argument("--view", action="store_true",
                    help="also play the bag to Foxglove (the live view, ws://localhost:PORT)")
    ap.add_argument("--view-port", type=int, default=None, metavar="PORT",
                    help="with --view: port on 127.0.0.1 (default: config/nodes.yaml's view.port, "
                         "8765; 0: any free port)")
    ap.add_argument("--verify", action="store_true",
                    help="re-drive a lockstep simulator with the recorded commands")
    ap.add_argument("--no-spawn", action="store_true",
                    help="with --verify: use a running simulator instead of starting one")
    ap.add_argument("--tolerance", type=float, default=1e-9,
                    help="with --verify: exit 1 if the deviation exceeds this")
    ap.add_argument("--timeout", type=float, default=30.0,
                    help="s to wait for services/samples")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    if not (args.rate > 0 and np.isfinite(args.rate)):
        ap.error(f"--rate: {args.rate} is outside the allowed range (0, inf)")
    for option, lo, hi in (("--wait-for-subscribers", 0.0, 3600.0), ("--marker-period", 0.001, 10.0),
                           ("--tolerance", 0.0, 1e6), ("--timeout", 0.1, 3600.0)):
        err = range_error(option, getattr(args, option[2:].replace("-", "_")), lo, hi)
        if err:
            ap.error(err)
    if args.view_port is not None and (err := range_error("--view-port", args.view_port,
                                                          *VIEW_PORT_RANGE)):
        ap.error(err)
    if args.view and args.verify:
        ap.error("--view plays a bag; --verify re-simulates it (one at a time)")
    return args


def main(argv: Sequence[str] | None = None) -> int:
    raw = list(sys.argv[1:] if argv is None else argv)
    ros_args = raw[raw.index("--ros-args"):] if "--ros-args" in raw else []
    args = parse_args(raw[:len(raw) - len(ros_args)])
    try:
        bag = bag_reader.Bag.open(args.bag)
        bag.check()         # a damaged bag is refused whole, before anything is published
    except errors.BagError as e:
        print(f"replay: error: BAG: {e}", file=sys.stderr)
        return ExitCode.BAD_INPUT
    world = None
    # A bag that recorded /arm/markers plays them; one without gets them drawn from its samples.
    if args.view or not (args.verify or args.no_markers or bag.counts.get(contract.MARKERS, 0) > 0):
        try:
            world = World.load(args.arm_file, args.arena_file)
        except ConfigError as e:
            print(f"replay: error: --arm-file/--arena-file: {e}", file=sys.stderr)
            return ExitCode.BAD_INPUT
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    sim = spawn_simulator(env) if args.verify and not args.no_spawn else None
    dds_profile.use_profile()
    rclpy.init(args=["replay", *ros_args], signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    node = Node(contract.REPLAY_NODE)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    code: int = ExitCode.DONE
    stack = contextlib.ExitStack()
    feed: fs.BagFeed | None = None
    try:
        if args.verify:
            out = Verifier(node, args.timeout).run(bag)
            ok = out["max_deviation"] <= args.tolerance
            out["ok"] = ok
            code = ExitCode.DONE if ok else ExitCode.FAILED
            print(json.dumps(out) if args.json else
                  f"verify {bag.path}: {out['steps']} lockstep steps re-simulated, largest deviation "
                  f"{out['max_deviation']:.3g} (q {out['max_deviation_q']:.3g} rad, qd "
                  f"{out['max_deviation_qd']:.3g} rad/s, effort {out['max_deviation_effort']:.3g} Nm)"
                  f" - {'reproduced' if ok else 'NOT reproduced'}", flush=True)
        else:
            payload = contract.BagInfo.from_custom_data(bag.custom_data).payload or 0.0
            print(f"replay: {fs.layout_hint()}", file=sys.stderr, flush=True)
            draw = world is not None and not (args.no_markers
                                              or bag.counts.get(contract.MARKERS, 0) > 0)
            markers = MarkerTrack(node, world, payload, round(args.marker_period * 1e9)) \
                if draw and world is not None else None
            if args.view and world is not None:
                view = start_view(world, args.view_port,
                                  None if markers is None else markers.period_ns)
                stack.callback(view.close)
                feed = fs.BagFeed(view, bag)
            counts = play(node, bag, args.rate, not args.no_clock, args.topics, stop,
                          args.wait_for_subscribers, markers, feed)
            print(json.dumps(counts) if args.json else
                  "replayed " + ", ".join(f"{n} on {t}" for t, n in counts.items()), flush=True)
            if feed is not None:
                print("replay: the bag ended; the view serves its last picture until Ctrl-C",
                      file=sys.stderr, flush=True)
                stop.wait()
    except (ReplayError, errors.BagError, errors.ContractError) as e:
        print(f"replay: error: {e}", file=sys.stderr)
        code = ExitCode.BAD_INPUT
    finally:
        stack.close()
        executor.shutdown(timeout_sec=1.0)
        spinner.join(timeout=2.0)
        node.destroy_node()
        rclpy.try_shutdown()
        if sim is not None:
            sim.stop()
    return code


if __name__ == "__main__":
    raise SystemExit(main())
