"""The learner's recorder: the graph's streams taken by a thread of its own from an rcl wait set
(outside the executor - an executor callback costs more than a lockstep step, docs/running.md), and
one trial's recording - its raw messages for the bag, the :class:`TrialStream` they make and its
live judgement.

Lockstep flow control: every ``contract.RECORDED_EVERY`` steps the recorder says on
``contract.RECORDED_THROUGH`` through which sample it has taken every sample and command; the
lockstep driver never runs more than ``contract.FLOW_WINDOW`` steps ahead of that, so a message
the recorder has not taken yet is always still in its writer's history (1000) and a reliable
repair finds it - the recorder cannot miss one however long it is held up."""

from __future__ import annotations

import bisect
import threading
import time
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, Header, String

from weightlift_ros.model.world import Task, World
from weightlift_ros.nodes import hot, qos
from weightlift_ros.nodes.markers import ArmMarkers
from weightlift_ros.rosio import cdr, contract, tf, typestore
from weightlift_ros.rosio.stream import TrialStream
from weightlift_ros.rosio.urdf import robot_description
from weightlift_ros.sim.judge import TrialJudge, judge_stream

# The recorder's own reader queues: deep, so that a burst (the lockstep driver runs as fast as it
# can) never overwrites a sample or command before the recorder took it. A reader's depth does
# not affect QoS compatibility with the writer's.
READER_DEPTH = 20000
REACK_S = 0.05          # s between repeated acknowledgements of an unchanged recording
_TYPES = {contract.JOINT_STATES: JointState, contract.COMMANDS: Float64MultiArray,
          contract.DIAGNOSTICS: DiagnosticArray, contract.TRIAL_START: Header,
          contract.ROBOT_DESCRIPTION: String}
# Kept between trials (the newest one): a transient-local topic the driver sends only on change.
_LATCHED = (contract.ROBOT_DESCRIPTION,)
# The scene of a bag (docs/bags.md, "Scene"): /tf at 50 Hz of sample time - smooth in a viewer
# (a display refreshes at 60 Hz; the arm moves at most ~10 rad/s, 0.2 rad per frame) for ~6 % of
# a bag's bytes, where every sample (1 kHz) would more than double it; /arm/markers at 10 Hz, as
# the simulator draws them live.
TF_PERIOD_NS = 20_000_000
MARKER_PERIOD_NS = 100_000_000


def decimated(stamps: list[int], not_before_ns: int, period_ns: int) -> list[int]:
    """Indices of the samples to draw: the first at or after ``not_before_ns``, then each one at
    least ``period_ns`` after the last drawn (a re-sent sample, same stamp, is drawn once), and
    the last sample, so the scene ends where the trial ended."""
    out: list[int] = []
    last = None
    for i, s in enumerate(stamps):
        if s < not_before_ns or (last is not None and s <= last):
            continue
        if last is None or s - stamps[out[-1]] >= period_ns:
            out.append(i)
        last = s
    if last is not None and stamps[out[-1]] != last:
        out.append(max(i for i, s in enumerate(stamps) if s == last))
    return out


class BagScene:
    """What a trial bag shows in a viewer besides its streams, from the recorded ``/joint_states``:
    ``/robot_description``, ``/tf_static``, ``/tf`` and ``/arm/markers`` (docs/bags.md)."""

    def __init__(self, world: World) -> None:
        self.world = world
        self.markers = ArmMarkers(world)
        self.reader = cdr.JointStateReader(world.arm.joint_names)
        self._chains: dict[str, tf.Chain] = {}
        self._generated: dict[float, str] = {}

    def chain(self, text: str) -> tf.Chain:
        if text not in self._chains:
            self._chains = {text: tf.Chain.from_urdf(text)}     # one payload at a time, mostly
        return self._chains[text]

    def description(self, recorded: bytes | None, payload: float) -> tuple[str, str]:
        """(URDF, where from): the driver's own (recorded) if it describes this payload, else the
        one generated from the learner's World (a driver that publishes none, or not yet)."""
        if recorded is not None:
            text = str(typestore.decode(contract.TOPICS[contract.ROBOT_DESCRIPTION].msgtype,
                                        recorded).data)
            if tf.payload_mass(text, contract.PAYLOAD_FRAME) == payload:
                return text, "driver"
        if payload not in self._generated:
            self._generated = {payload: robot_description(self.world, payload)}
        return self._generated[payload], "learner"

    def messages(self, recorded: list[tuple[str, int, bytes]], topics: tuple[str, ...],
                 payload: float, not_before_ns: int, description: bytes | None
                 ) -> tuple[list[tuple[str, int, bytes]], str]:
        """The scene's messages for the ``topics`` asked for, and where the description came from."""
        wanted = [t for t in contract.SCENE if t in topics]
        if not wanted:
            return [], ""
        samples = [(t, d) for topic, t, d in recorded if topic == contract.JOINT_STATES]
        start = min((t for _, t, _ in recorded), default=not_before_ns)
        text, source = self.description(description, payload)
        chain = self.chain(text)
        out: list[tuple[str, int, bytes]] = []
        if contract.ROBOT_DESCRIPTION in wanted:
            out.append((contract.ROBOT_DESCRIPTION, start, bytes(serialize_message(String(data=text)))))
        if contract.TF_STATIC in wanted:
            out.append((contract.TF_STATIC, start, tf.tf_cdr(chain.static(), start)))
        stamps = [cdr.read_header_stamp(d) for _, d in samples]
        names = self.world.arm.joint_names
        for topic, period in ((contract.TF, TF_PERIOD_NS), (contract.MARKERS, MARKER_PERIOD_NS)):
            if topic not in wanted:
                continue
            for i in decimated(stamps, not_before_ns, period):
                stamp = self.reader.read(samples[i][1])
                if topic == contract.TF:
                    data = tf.tf_cdr(chain.transforms(dict(zip(names, self.reader.q.tolist(),
                                                                   strict=True))), stamp)
                else:
                    data = self.markers.serialized(self.reader.q, payload, stamp)
                out.append((topic, samples[i][0], data))
        return out, source

_DEEP = (contract.JOINT_STATES, contract.COMMANDS, contract.DIAGNOSTICS)


def warm_up(task: Task) -> None:
    """Compile the judge's formulas for the array kinds the streams may hand it (read-only views of
    received bytes, copies) before the first trial: compiling in the middle of trial 0 would stall
    the recorder thread for half a second."""
    view = np.frombuffer(bytes(24), "<f8", 3)
    TrialJudge(task, 0).update(0, view, view, view)
    z3 = np.zeros(3)
    TrialJudge(task, 0).update(0, z3, z3, z3)
    z = np.zeros((2, 3))
    judge_stream(task, 0, np.array([0, 1], dtype=np.int64), z, z, z, [])
    # rosbags builds its CDR readers on first use
    types = typestore.typestore().types
    header = types["std_msgs/msg/Header"](
        stamp=types["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id="")
    for msgtype, msg in (("std_msgs/msg/Header", header), (
            "diagnostic_msgs/msg/DiagnosticArray",
            types["diagnostic_msgs/msg/DiagnosticArray"](header=header, status=[]))):
        typestore.decode(msgtype, typestore.encode(msgtype, msg))


class TrialRecording:
    """The messages of one trial as they arrive (recorder thread), the stream they make and the
    live judgement. Everything is appended under one lock; the learning loop only reads."""

    def __init__(self, task: Task, topics: tuple[str, ...], not_before_ns: int, dt_ns: int) -> None:
        self.topics = topics
        self.messages: list[tuple[str, int, bytes]] = []
        self.stream = TrialStream(not_before_ns=not_before_ns, dt_ns=dt_ns, task=task)
        self.dt_ns = dt_ns
        self.clock_ns = not_before_ns       # the newest sample stamp seen: the sim clock
        self.decided = threading.Event()
        self.started = threading.Event()
        self.missing = 0
        self.commands = 0
        self.last_add = time.monotonic()
        self.lock = threading.Lock()

    def add(self, topic: str, data: bytes) -> None:
        self.last_add = time.monotonic()
        with self.lock:
            s = self.stream
            if topic in contract.JUDGED:
                if s.add(topic, data) and topic == contract.JOINT_STATES:
                    self.clock_ns = s.stamps[-1]
            log_time = s.stamps[-1] if topic == contract.JOINT_STATES and s.stamps else self.clock_ns
            if topic in self.topics or topic in contract.JUDGED:
                self.messages.append((topic, log_time, data))
            if topic == contract.COMMANDS:
                self.commands += 1
            if s.t0_ns is not None:
                self.started.set()
            if s.live is not None:
                self.decided.set()

    def recorded_through(self) -> int:
        """Steps since the reset through which every sample and command was taken: sample k is
        published after command k - 1, so sample ``m`` and the ``m`` commands before it (the
        samples alone when the commands are not recorded, hence not taken)."""
        sample = (self.clock_ns - self.stream.not_before_ns) // self.dt_ns
        return min(sample, self.commands) if contract.COMMANDS in self.topics else sample

    def samples_since_start(self) -> int:
        t0 = self.stream.t0_ns
        if t0 is None:
            return 0
        with self.lock:
            return len(self.stream.stamps) - bisect.bisect_left(self.stream.stamps, t0)

    def recorded(self) -> list[tuple[str, int, bytes]]:
        with self.lock:
            return [m for m in self.messages if m[0] in self.topics]


class Recorder:
    """Raw subscriptions to the judged topics and to ``record``; hands each message to the
    current :class:`TrialRecording` (none between trials: those messages are dropped)."""

    def __init__(self, node: Node, record: tuple[str, ...], world: World | None = None) -> None:
        self.node = node
        self.record = record
        self.current: TrialRecording | None = None
        self.latched: dict[str, bytes] = {}
        self.scene = BagScene(world) if world is not None else None
        self._described: set[str] = set()
        self.topics = [t for t in sorted(set(contract.JUDGED) | set(record)) if t in _TYPES]
        self._group = hot.HotCallbackGroup()
        self.subs = [node.create_subscription(
            _TYPES[t], contract.relative(t), _ignore,
            qos.profile(t, READER_DEPTH if t in _DEEP else None),
            raw=True, callback_group=self._group) for t in self.topics]
        self._hot = hot.HotSubscriptions(node, self.subs, self._group)
        self._ack_pub = node.create_publisher(Header, contract.relative(contract.RECORDED_THROUGH),
                                              qos.profile(contract.RECORDED_THROUGH))
        self._ack = Header()
        self._acked: tuple[TrialRecording | None, int] = (None, 0)
        self._acked_at = 0.0
        self._closing = threading.Event()
        self._thread = threading.Thread(target=self._take_loop, name="learner-streams", daemon=True)
        self._thread.start()

    def publishers_missing(self, topics: tuple[str, ...]) -> list[str]:
        return [s.topic_name for t, s in zip(self.topics, self.subs, strict=True)
                if t in topics and s.get_publisher_count() == 0]

    def _take_loop(self) -> None:
        hot_subs, topics = self._hot, self.topics
        while not self._closing.is_set():
            hot_subs.wait(round(REACK_S * 1e9))
            for i, topic in enumerate(topics):
                while (data := hot_subs.take(i)) is not None:
                    if topic in _LATCHED:
                        self.latched[topic] = data
                        continue
                    rec = self.current
                    if rec is None:
                        continue
                    try:
                        rec.add(topic, data)
                    except Exception as e:  # noqa: BLE001 - a malformed message: say so, go on
                        self.node.get_logger().error(f"{topic}: {e}", throttle_duration_sec=5.0)
            self._acknowledge(self.current)

    def _acknowledge(self, rec: TrialRecording | None) -> None:
        """Tell the lockstep driver how far this trial is recorded, every RECORDED_EVERY steps
        (an acknowledgement per step would cost the learner more than the step itself), and again
        every REACK_S: a dropped acknowledgement that would release a held command is otherwise
        repaired only at the writer's periodic heartbeat, seconds later (seen under load)."""
        if rec is None:
            return
        through = rec.recorded_through()
        acked_rec, acked = self._acked
        now = time.monotonic()
        if (acked_rec is rec and through - acked < contract.RECORDED_EVERY
                and now - self._acked_at < REACK_S):
            return
        self._acked, self._acked_at = (rec, through), now
        stamp = rec.stream.not_before_ns + through * rec.dt_ns
        self._ack.stamp.sec, self._ack.stamp.nanosec = divmod(stamp, 1_000_000_000)
        self._ack_pub.publish(self._ack)

    def bag_messages(self, rec: TrialRecording, payload: float) -> list[tuple[str, int, bytes]]:
        """A trial's messages for its bag: what was recorded and, if asked for, the scene."""
        msgs = rec.recorded()
        if self.scene is None:
            return msgs
        scene, source = self.scene.messages(msgs, self.record, payload, rec.stream.not_before_ns,
                                            self.latched.get(contract.ROBOT_DESCRIPTION))
        if source and source not in self._described:
            self._described.add(source)
            self.node.get_logger().info(
                f"bags: {contract.ROBOT_DESCRIPTION} " + ("as the driver published it" if source ==
                "driver" else "generated from the learner's arm model (the driver published none "
                "for this payload)"))
        return [*scene, *msgs]

    def close(self) -> None:
        self._closing.set()
        self._hot.wake()
        self._thread.join(timeout=2.0)


def _ignore(_msg: Any) -> None:
    """The subscriptions' callback: never called (the recorder thread takes the messages)."""
