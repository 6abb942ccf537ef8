"""The learner node (node ``learner``): the core's shaping schedule and simple random search, each
evaluation a real trial over the graph, through nothing but the driver contract
(docs/interfaces.md):

1. set the driver's ``payload_mass`` and sensor noise (``/arm_simulator/set_parameters``),
2. ``/arm_simulator/reset`` (its answer names the first sample's stamp),
3. set the policy (``/motor_program/set_parameters_atomically``),
4. clear the recording, ``/motor_program/start_trial``,
5. judge live (:class:`weightlift_ros.sim.judge.TrialJudge`) from ``/joint_states``, the driver's
   ``/diagnostics`` events and t = 0 from ``/motor_program/trial_start``, until decided,
6. ``/motor_program/stop``; the final judgement is :func:`weightlift_ros.sim.judge.judge_stream` over
   exactly the recorded messages (the reading ``weightlift evaluate`` makes of the bag),
7. write the trial's bag, publish ``/learner/trials``, append the record to ``trials.jsonl``.

The initial motor program comes from the imitation trial (paper §3.2). With ``imitation: graph``
(the default) it is a trial over the graph like the others, at 0 kg and without sensor noise:
the controller's ``~/start_imitation`` switches on convergence and its ``~/stop`` answer names the
switching times t*_i; the trial is recorded to ``bags/imitation`` and summed up in
``imitation.json``. On a lockstep graph its times equal the in-process
:func:`weightlift_ros.engine.imitation.imitation_program` to the last digit; on a real arm they are the arm's
own. ``imitation: in_process`` computes them on the core model instead. A resumed run takes the
initial program from its ``config.json`` and does not repeat the demonstration.

Resume: with the same ``output_dir`` and ``run``, the records in ``trials.jsonl`` are replayed
(:meth:`ShapingRun.replay`) and learning continues at the first unfinished trial. A trial counts as
finished once its line is in ``trials.jsonl``; its bag was renamed into place just before.

The learning loop runs in the main thread and waits on service futures; the executor spins in a
thread of its own, so no service call can deadlock it.
"""

from __future__ import annotations

import bisect
import json
import re
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rcl_interfaces.srv import GetParameters, SetParameters, SetParametersAtomically
from rclpy.client import Client
from rclpy.exceptions import ParameterException
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, Header
from std_srvs.srv import Trigger

from weightlift_ros.engine.imitation import imitation_program
from weightlift_ros.model.errors import ConfigError
from weightlift_ros.model.units import NOISE_STD_RANGE, SEED_RANGE
from weightlift_ros.model.world import World
from weightlift_ros.nodes import descriptors, hot, qos
from weightlift_ros.policy.imitation import imitation_switch_times, untimed_program
from weightlift_ros.policy.motor_program import MotorProgram
from weightlift_ros.rosio import bag_writer, contract, stream, typestore
from weightlift_ros.run.learn import run_config
from weightlift_ros.run.records import RunFolder
from weightlift_ros.search.schedule import SCHEDULE_PARAMETERS, ShapingSchedule
from weightlift_ros.search.shaping import ShapingRun, TrialRequest
from weightlift_ros.sim.judge import TrialJudge, TrialResult, judge_stream
from weightlift_ros.sim.noise import SensorNoise

DRIVER = "/arm_simulator"
IMITATION_MODES = ("graph", "in_process")
CONTROLLER = "/motor_program"
# The learner's own reader queues: deep, so that a burst (the lockstep driver runs as fast as it
# can) never overwrites a sample or command before the learner took it. A reader's depth does not
# affect QoS compatibility with the writer's.
READER_DEPTH = 20000


def deep(profile: QoSProfile) -> QoSProfile:
    return QoSProfile(history=profile.history, depth=READER_DEPTH, reliability=profile.reliability,
                      durability=profile.durability)


def _ignore(_msg: Any) -> None:
    """The subscriptions' callback: never called (the streams thread takes the messages)."""


class LearnerError(RuntimeError):
    pass


class Interrupted(Exception):
    pass


class LostSamples(LearnerError):
    def __init__(self, msg: str, judged: tuple[TrialResult, TrialRecording], said: str) -> None:
        super().__init__(msg)
        self.judged = judged
        self.said = said            # the controller's answer to ~/stop


class Unrepeatable(LearnerError):
    """An error that trying again would only repeat."""


# --- parameters -----------------------------------------------------------------------------
SCHEDULE_DOUBLES = {k: v for k, v in SCHEDULE_PARAMETERS.items() if isinstance(v[0], float)}
SCHEDULE_INTS = {k: v for k, v in SCHEDULE_PARAMETERS.items() if isinstance(v[0], int)}
OTHER_DOUBLES = {
    "noise_q_std": (0.0, *NOISE_STD_RANGE, "sensor noise std on measured q, rad (sent to the driver)"),
    "noise_qd_std": (0.0, *NOISE_STD_RANGE, "sensor noise std on measured qd, rad/s (sent to the driver)"),
    "service_timeout": (10.0, 0.1, 600.0, "s to wait for one service answer"),
    "startup_timeout": (60.0, 0.1, 3600.0, "s to wait for the driver and controller services"),
    "trial_timeout": (60.0, 0.1, 3600.0, "wall-clock s a trial may take before it is retried"),
    "settle_time": (0.02, 0.0, 5.0, "s of quiet (lockstep) or s (realtime) to record after stop"),
}
OTHER_INTS = {
    "seed": (1, *SEED_RANGE, "seed of the search"),
    "run": (0, 0, 999, "run index: output_dir/run_NNN"),
    "noise_seed": (0, *SEED_RANGE, "trial k's driver noise seed is noise_seed + k"),
    "trial_retries": (2, 0, 100, "retries of a trial that timed out or lost its services"),
    "max_trials": (0, 0, 10**9, "stop after this many trials in this process (0: no limit)"),
}
OTHER_STRINGS = {
    "optimizer": ("srs", "the optimizer of both phases"),
    "output_dir": ("bags", "output folder (run_NNN/ below it); reused to resume"),
    "arm_file": ("arm.yaml", "arm/task parameter file of the judge and the imitation trial"),
    "imitation": ("graph", "where the imitation trial runs: graph (a trial over the driver) or "
                  "in_process (on the core model)"),
    "arena_file": ("arena.yaml", "arena parameter file of the imitation trial"),
}


def _nest(flat: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in flat.items():
        d = out
        parts = key.split(".")
        for p in parts[:-1]:
            d = d.setdefault(p, {})
        d[parts[-1]] = value
    return out


def record_topics(value: Any) -> tuple[str, ...]:
    """``record``: true (every recorded topic), false (no bags) or a list of topic names."""
    if isinstance(value, bool):
        return contract.RECORDED if value else ()
    if isinstance(value, (list, tuple)) and all(isinstance(t, str) for t in value):
        bad = [t for t in value if t not in contract.RECORDED]
        if bad:
            raise ConfigError(f"record: unknown topic(s) {bad}; allowed: true, false or a list "
                              f"from {list(contract.RECORDED)}")
        return tuple(t for t in contract.RECORDED if t in value)
    raise ConfigError(f"record: expected true, false or a list of topics from "
                      f"{list(contract.RECORDED)}, got {value!r}")


def status_of(req: TrialRequest, rec: dict[str, Any], extra: dict[str, Any]) -> DiagnosticStatus:
    """A trial's ``/learner/trials`` message: its record as key/values (floats exact, via repr)."""
    def text(v: Any) -> str:
        if isinstance(v, float):
            return repr(v)
        if isinstance(v, (dict, list)):
            return json.dumps(v)
        return str(v)

    prog = req.program.to_json()
    values = {"run": rec["run"], "trial": rec["trial"], "payload": rec["payload"],
              "phase": rec["phase"], "phase_trial": rec["phase_trial"], "sigma": rec["sigma"],
              "cost": rec["cost"], "outcome": rec["outcome"], "duration": rec["duration"],
              "effort": rec["effort"], "steps": rec["steps"], "best_cost": rec["best_cost"],
              "coupling": rec["coupling"], **{k: prog[k] for k in (
                  "via_points", "goal", "gains", "switch_times", "final_target", "kp", "kv",
                  "torque_limit")}, **extra}
    return DiagnosticStatus(
        level=DiagnosticStatus.OK if rec["outcome"] == "goal" else DiagnosticStatus.WARN,
        name=f"learner: run {rec['run']} trial {rec['trial']}",
        message=f"{rec['outcome']}, cost {rec['cost']:.6f}",
        hardware_id="",
        values=[KeyValue(key=k, value=text(v)) for k, v in values.items()])


def policy_parameters(program: MotorProgram) -> list[Parameter]:
    """The controller's policy parameters (docs/interfaces.md) for one motor program."""
    d = program.to_json()

    def flat(key: str) -> list[float]:
        return [float(x) for x in program_array(d[key])]

    return [
        Parameter("via_points", Parameter.Type.DOUBLE_ARRAY, flat("via_points")),
        Parameter("goal", Parameter.Type.DOUBLE_ARRAY, flat("goal")),
        Parameter("gains", Parameter.Type.DOUBLE_ARRAY, flat("gains")),
        Parameter("switch_times", Parameter.Type.DOUBLE_ARRAY, flat("switch_times")),
        Parameter("final_target", Parameter.Type.DOUBLE_ARRAY, flat("final_target")),
        Parameter("kp", Parameter.Type.DOUBLE, float(program.kp)),
        Parameter("kv", Parameter.Type.DOUBLE, float(program.kv)),
        Parameter("torque_limit", Parameter.Type.DOUBLE, float(program.torque_limit)),
    ]


def program_array(v: Any) -> list[float]:
    if isinstance(v, list):
        out: list[float] = []
        for x in v:
            out.extend(program_array(x))
        return out
    return [float(v)]


# --- recording and live judgement -----------------------------------------------------------
def warm_up(task: Any) -> None:
    """Compile the judge's formulas for the array kinds the streams hand it - read-only views of
    the received bytes live, copies afterwards - before the first trial: compiling in the middle
    of trial 0 would stall the streams thread for half a second."""
    view = np.frombuffer(bytes(24), "<f8", 3)
    TrialJudge(task, 0).update(0, view, view, view)
    z = np.zeros((2, 3))
    judge_stream(task, 0, np.array([0, 1], dtype=np.int64), z, z, z, [])
    # rosbags builds its CDR readers on first use
    ts = typestore.typestore()
    for topic in (contract.DIAGNOSTICS, contract.TRIAL_START):
        msgtype = contract.TOPICS[topic].msgtype
        typestore.decode(msgtype, typestore.encode(msgtype, _empty(ts, msgtype)))


def _empty(ts: Any, msgtype: str) -> Any:
    T = ts.types
    stamp = T["builtin_interfaces/msg/Time"](sec=0, nanosec=0)
    header = T["std_msgs/msg/Header"](stamp=stamp, frame_id="")
    if msgtype == "std_msgs/msg/Header":
        return header
    return T[msgtype](header=header, status=[])


class TrialRecording:
    """The messages of one trial as they arrive (executor thread), the stream they make and the
    live judgement. Everything is appended under one lock; the learning loop only reads."""

    def __init__(self, task: Any, topics: tuple[str, ...], not_before_ns: int, dt_ns: int) -> None:
        self.task = task
        self.topics = topics
        self.messages: list[tuple[str, int, bytes]] = []
        self.stream = stream.TrialStream(not_before_ns=not_before_ns, dt_ns=dt_ns)
        self.clock_ns = not_before_ns       # the newest sample stamp seen: the sim clock
        self.judge: TrialJudge | None = None
        self._next = 0
        self.live: TrialResult | None = None
        self.decided = threading.Event()
        self.started = threading.Event()
        self.missing = 0
        self.commands = 0
        self.last_add = time.monotonic()
        self.lock = threading.Lock()

    def add(self, topic: str, data: bytes) -> None:
        self.last_add = time.monotonic()
        with self.lock:
            if topic == contract.JOINT_STATES:
                new = self.stream.add(topic, data)
                if new:
                    self.clock_ns = self.stream.stamps[-1]
                log_time = self.stream.stamps[-1] if self.stream.stamps else self.clock_ns
            else:
                if topic in contract.JUDGED:
                    self.stream.add(topic, data)
                log_time = self.clock_ns
            if topic in self.topics or topic in contract.JUDGED:
                self.messages.append((topic, log_time, data))
            if topic == contract.COMMANDS:
                self.commands += 1
            if self.stream.t0_ns is not None:
                self.started.set()
                self._poll()

    def _poll(self) -> None:
        if self.live is not None:
            return
        s = self.stream
        assert s.t0_ns is not None
        if self.judge is None:
            self.judge = TrialJudge(self.task, s.t0_ns)
        t0 = s.t0_ns
        while self._next < len(s.stamps):
            i = self._next
            self._next += 1
            stamp = s.stamps[i]
            if stamp < t0:
                continue
            events = [e for e in s.events if t0 <= e[0] <= stamp]
            name = min(events)[1] if events else None
            r = self.judge.update(stamp, s.q[i], s.qd[i], s.effort[i], name)
            if r is not None:
                self.live = r
                self.decided.set()
                return

    def samples_since_start(self) -> int:
        t0 = self.stream.t0_ns
        if t0 is None:
            return 0
        with self.lock:
            return len(self.stream.stamps) - bisect.bisect_left(self.stream.stamps, t0)

    def recorded(self) -> list[tuple[str, int, bytes]]:
        with self.lock:
            return [m for m in self.messages if m[0] in self.topics]


# --- the node -------------------------------------------------------------------------------
class Learner(Node):
    def __init__(self, stop: threading.Event | None = None) -> None:
        super().__init__("learner")
        self.stop_event = stop or threading.Event()
        self._declare()
        self.world = World.load(self.p("arm_file"), self.p("arena_file"))
        self.schedule = ShapingSchedule.from_params(self._schedule_params())
        self.record = record_topics(self.get_parameter("record").value)
        self.noise = SensorNoise(self.p("noise_q_std"), self.p("noise_qd_std"),
                                 self.p("noise_seed")).validate()
        self.folder = RunFolder(self.p("output_dir"), self.p("run"))
        if self.p("imitation") not in IMITATION_MODES:
            raise ConfigError(f"imitation: {self.p('imitation')!r} is not one of "
                              f"{', '.join(IMITATION_MODES)}")
        self._recording: TrialRecording | None = None
        self.mode = "unknown"

        subscribed = set(contract.JUDGED) | set(self.record)
        profiles = {contract.JOINT_STATES: deep(qos.JOINT_STATES_QOS),
               contract.COMMANDS: deep(qos.COMMANDS_QOS),
               contract.DIAGNOSTICS: deep(qos.DIAGNOSTICS_QOS),
               contract.TRIAL_START: qos.TRIAL_START_QOS}
        types = {contract.JOINT_STATES: JointState, contract.COMMANDS: Float64MultiArray,
                 contract.DIAGNOSTICS: DiagnosticArray, contract.TRIAL_START: Header}
        # The streams are taken by a thread of our own from an rcl wait set, outside the
        # executor (docs/running.md): an executor callback costs more than a lockstep step.
        self._topics = [t for t in sorted(subscribed) if t in types]
        self._hot_group = hot.HotCallbackGroup()
        self._subs = [self.create_subscription(types[t], t, _ignore, profiles[t], raw=True,
                                               callback_group=self._hot_group)
                      for t in self._topics]
        self._hot = hot.HotSubscriptions(self, self._subs, self._hot_group)
        self._closing = threading.Event()
        self._taker = threading.Thread(target=self._take_loop, name="learner-streams", daemon=True)
        self._taker.start()
        self.trials_pub = self.create_publisher(DiagnosticStatus, contract.TRIALS, qos.TRIALS_QOS)
        self.reset_cli = self.create_client(Trigger, f"{DRIVER}/reset")
        self.driver_set = self.create_client(SetParameters, f"{DRIVER}/set_parameters")
        self.driver_get = self.create_client(GetParameters, f"{DRIVER}/get_parameters")
        self.policy_set = self.create_client(SetParametersAtomically,
                                             f"{CONTROLLER}/set_parameters_atomically")
        self.start_cli = self.create_client(Trigger, f"{CONTROLLER}/start_trial")
        self.imitation_cli = self.create_client(Trigger, f"{CONTROLLER}/start_imitation")
        self.stop_cli = self.create_client(Trigger, f"{CONTROLLER}/stop")

    # parameters
    def _declare(self) -> None:
        for name, (default, lo, hi, text) in {**SCHEDULE_DOUBLES, **OTHER_DOUBLES}.items():
            self.declare_parameter(name, float(default), descriptors.float_descriptor(text, lo, hi))
        for name, (idefault, ilo, ihi, text) in {**SCHEDULE_INTS, **OTHER_INTS}.items():
            self.declare_parameter(name, int(idefault), descriptors.int_descriptor(text, int(ilo), int(ihi)))
        for name, (sdefault, text) in OTHER_STRINGS.items():
            self.declare_parameter(name, sdefault, descriptors.string_descriptor(text))
        self.declare_parameter("record", True, ParameterDescriptor(
            dynamic_typing=True, description="true, false or a list of topics to record"))
        self.declare_parameter("verbose", False, ParameterDescriptor(
            type=ParameterType.PARAMETER_BOOL, description="log every trial"))
        self.declare_parameter("retry_lost_samples", True, ParameterDescriptor(
            type=ParameterType.PARAMETER_BOOL,
            description="lockstep: run a trial again if the transport lost samples"))

    def p(self, name: str) -> Any:
        return self.get_parameter(name).value

    def _schedule_params(self) -> dict[str, Any]:
        flat = {k: self.p(k) for k in {**SCHEDULE_DOUBLES, **SCHEDULE_INTS}}
        flat["optimizer"] = self.p("optimizer")
        return _nest(flat)

    # recording
    def _take_loop(self) -> None:
        hot, topics = self._hot, self._topics
        while not self._closing.is_set():
            hot.wait(100_000_000)
            for i, topic in enumerate(topics):
                while (data := hot.take(i)) is not None:
                    rec = self._recording
                    if rec is None:
                        continue
                    try:
                        rec.add(topic, data)
                    except Exception as e:  # noqa: BLE001 - a malformed message: say so, go on
                        self.get_logger().error(f"{topic}: {e}", throttle_duration_sec=5.0)

    def close(self) -> None:
        self._closing.set()
        self._hot.wake()
        self._taker.join(timeout=2.0)

    # service calls from the learning loop
    def _wait(self, future: Any, what: str, timeout: float, interruptible: bool = True) -> Any:
        done = threading.Event()
        future.add_done_callback(lambda _f: done.set())
        deadline = time.monotonic() + timeout
        while not done.wait(0.05):
            if interruptible and self.stop_event.is_set():
                raise Interrupted
            if time.monotonic() > deadline:
                raise LearnerError(f"{what}: no answer within {timeout:g} s")
        exc = future.exception()
        if exc is not None:
            raise LearnerError(f"{what}: {exc}")
        return future.result()

    def call(self, client: Any, request: Any, what: str, interruptible: bool = True) -> Any:
        timeout = self.p("service_timeout") if interruptible else min(2.0, self.p("service_timeout"))
        return self._wait(client.call_async(request), what, timeout, interruptible)

    def trigger(self, client: Any, what: str, interruptible: bool = True) -> str:
        res = self.call(client, Trigger.Request(), what, interruptible)
        if not res.success:
            raise LearnerError(f"{what} refused: {res.message}")
        return str(res.message)

    def wait_for_graph(self, imitation: bool) -> None:
        """The driver's and controller's services (``~/start_imitation`` too if ``imitation``)
        and the streams' publishers."""
        deadline = time.monotonic() + self.p("startup_timeout")
        clients = [self.reset_cli, self.driver_set, self.policy_set, self.start_cli, self.stop_cli]
        if imitation:
            clients.append(self.imitation_cli)
        for c in clients:
            while not c.wait_for_service(timeout_sec=0.2):
                if self.stop_event.is_set():
                    raise Interrupted
                if time.monotonic() > deadline:
                    hint = (" (a controller without the imitation trial? imitation: in_process "
                            "computes it on the model)" if c is self.imitation_cli
                            else " (is the graph running?)")
                    raise LearnerError(f"service {c.srv_name} not available within "
                                       f"{self.p('startup_timeout'):g} s{hint}")
        # A service being up does not mean the topics are matched: wait until every recorded
        # stream has its publisher, or the first trial's bag would miss its beginning.
        # (/diagnostics and /motor_program/trial_start may have no publisher yet: transient local
        # or sent only on events.)
        needed = [s for s in self._subs if s.topic_name in (contract.JOINT_STATES, contract.COMMANDS)]
        while not all(s.get_publisher_count() > 0 for s in needed):
            if self.stop_event.is_set():
                raise Interrupted
            if time.monotonic() > deadline:
                missing = [s.topic_name for s in needed if s.get_publisher_count() == 0]
                raise LearnerError(f"no publisher on {', '.join(missing)} within "
                                   f"{self.p('startup_timeout'):g} s")
            time.sleep(0.05)

    def driver_mode(self) -> str:
        """The simulator's ``mode`` parameter if it has one (a real driver has none)."""
        if not self.driver_get.wait_for_service(timeout_sec=1.0):
            return "unknown"
        try:
            res = self.call(self.driver_get, GetParameters.Request(names=["mode"]), "get mode")
        except LearnerError:
            return "unknown"
        if res.values and res.values[0].type == ParameterType.PARAMETER_STRING:
            return str(res.values[0].string_value)
        return "unknown"

    def set_driver(self, payload: float, noise: SensorNoise) -> None:
        params = [Parameter("payload_mass", Parameter.Type.DOUBLE, float(payload)),
                  Parameter("noise_q_std", Parameter.Type.DOUBLE, float(noise.q_std)),
                  Parameter("noise_qd_std", Parameter.Type.DOUBLE, float(noise.qd_std)),
                  Parameter("noise_seed", Parameter.Type.INTEGER, int(noise.seed))]
        res = self.call(self.driver_set, SetParameters.Request(
            parameters=[p.to_parameter_msg() for p in params]), "set driver parameters")
        for prm, r in zip(params, res.results, strict=True):
            if not r.successful:
                raise LearnerError(f"driver rejected {prm.name}: {r.reason}")

    def set_policy(self, program: MotorProgram) -> None:
        msgs: list[ParameterMsg] = [p.to_parameter_msg() for p in policy_parameters(program)]
        res = self.call(self.policy_set, SetParametersAtomically.Request(parameters=msgs),
                        "set policy")
        if not res.result.successful:
            raise LearnerError(f"controller rejected the policy: {res.result.reason}")

    # one trial
    def run_trial(self, req: TrialRequest) -> tuple[TrialResult, TrialRecording]:
        noise = SensorNoise(self.noise.q_std, self.noise.qd_std, self.noise.seed + req.trial)
        result, rec, _ = self._trial(f"trial {req.trial}", req.payload, noise, req.program,
                                     self.start_cli)
        return result, rec

    def _trial(self, label: str, payload: float, noise: SensorNoise, program: MotorProgram,
               start: Client) -> tuple[TrialResult, TrialRecording, str]:
        """One trial over the graph, started by ``start`` (``~/start_trial`` or
        ``~/start_imitation``); also returns the controller's answer to ``~/stop``."""
        self.set_driver(payload, noise)
        msg = self.trigger(self.reset_cli, "reset")
        try:
            t0_reset = int(msg.split("t0_ns=", 1)[1].split()[0])
        except (IndexError, ValueError):
            raise LearnerError(f"reset: expected 't0_ns=<stamp>' in the answer, got {msg!r}") from None
        self.set_policy(program)
        rec = TrialRecording(self.world.task, self.record, t0_reset, self.world.arm.dt_ns)
        self._recording = rec
        said = ""
        try:
            self.trigger(start, start.srv_name.rsplit("/", 1)[-1])
            deadline = time.monotonic() + self.p("trial_timeout")
            while not rec.decided.wait(0.02):
                if self.stop_event.is_set():
                    raise Interrupted
                if time.monotonic() > deadline:
                    state = "started" if rec.started.is_set() else "no trial_start seen"
                    raise LearnerError(f"{label}: not decided within "
                                       f"{self.p('trial_timeout'):g} s ({state}, "
                                       f"{len(rec.stream.stamps)} samples)")
        finally:
            answered = None
            try:
                # Also when interrupted: leave no controller driving the arm.
                said = self.trigger(self.stop_cli, "stop", interruptible=not self.stop_event.is_set())
                m = re.search(r"answered (\d+) samples", said)
                answered = int(m.group(1)) if m else None
            except (LearnerError, Interrupted):
                if not self.stop_event.is_set():
                    raise
            self._settle(rec, answered)
            self._recording = None
        with rec.lock:
            result = rec.stream.judge(self.world.task)
        if result is None:
            raise LearnerError(f"{label}: the recorded stream is undecided")
        assert rec.stream.t0_ns is not None
        lost_samples = rec.stream.missing_samples(rec.stream.t0_ns + round(result.duration * 1e9))
        lost_commands = 0
        samples = rec.samples_since_start()
        if self.mode == "lockstep" and contract.COMMANDS in self.record:
            # Lockstep: one command per sample from t = 0 on, none for the last one.
            lost_commands = abs(samples - 1 - rec.commands)
        rec.missing = lost_samples + lost_commands
        if rec.missing and self.mode == "lockstep" and self.p("retry_lost_samples"):
            # The transport lost messages (a reliable writer repairs only from its history of
            # 1000): a lockstep trial is deterministic, so run it again rather than judge a
            # stream with a hole in it.
            raise LostSamples(f"{label}: messages lost in transport ({lost_samples} "
                              f"samples, {lost_commands} commands: {samples} samples and "
                              f"{rec.commands} commands recorded)",
                              (result, rec), said)
        return result, rec, said

    def imitation_over_graph(self) -> MotorProgram:
        """The imitation trial as a trial over the graph (0 kg, no sensor noise); the initial
        motor program from the switching times the controller reports. On a realtime graph a
        demonstration that did not converge at every controller (the arm can stall) is tried
        again; a lockstep one would only repeat itself."""
        untimed = untimed_program(self.world)
        stages = untimed.n_controllers
        tries = self.p("trial_retries") + 1
        for i in range(tries):
            try:
                try:
                    result, rec, said = self._trial("the imitation trial", 0.0, SensorNoise(),
                                                    untimed, self.imitation_cli)
                except LostSamples as e:
                    if i + 1 < tries:
                        raise
                    (result, rec), said = e.judged, e.said    # judged as recorded
                m = re.search(r"switch_times=(\[[^\]]*\])", said)
                if m is None:
                    raise Unrepeatable(f"imitation: expected 'switch_times=[...]' in the "
                                       f"controller's stop answer, got {said!r}")
                times = imitation_switch_times(json.loads(m.group(1)), stages, result)
                self._save_imitation(result, rec, times)
                if not (result.success and len(times) == stages):
                    error = Unrepeatable if self.mode == "lockstep" else LearnerError
                    raise error(f"the imitation trial did not converge at every controller "
                                f"(outcome {result.outcome}, switch times {times})")
                break
            except LearnerError as e:
                if isinstance(e, Unrepeatable) or i + 1 >= tries:
                    raise
                self.get_logger().warning(f"{e}; retrying the imitation trial ({i + 1}/{tries - 1})")
        self.get_logger().info(f"imitation trial over the graph: {result.outcome}, switch times "
                               f"{[round(t, 4) for t in times]} s, cost {result.cost:.3f} Nm*s")
        return MotorProgram.initial(self.world, times)

    def _bag_custom_data(self, trial: int | str, payload: float, phase: str, noise: SensorNoise,
                         rec: TrialRecording) -> dict[str, str]:
        """What a trial's bag says of itself (``weightlift evaluate`` and ``replay`` read it)."""
        return {f"weightlift_ros.{k}": json.dumps(v) for k, v in {
            "run": self.p("run"), "trial": trial, "payload": payload, "phase": phase,
            "mode": self.mode, "noise_q_std": noise.q_std, "noise_qd_std": noise.qd_std,
            "noise_seed": noise.seed, "not_before_ns": rec.stream.not_before_ns,
            "t0_ns": rec.stream.t0_ns}.items()}

    def _save_imitation(self, result: TrialResult, rec: TrialRecording, times: list[float]) -> None:
        info = {"evaluator": "ros_graph", "mode": self.mode, "outcome": result.outcome,
                "cost": result.cost, "duration": result.duration, "switch_times": times,
                "t0_ns": rec.stream.t0_ns, "lost_messages": rec.missing}
        if self.record:
            custom = self._bag_custom_data("imitation", 0.0, "imitation", SensorNoise(), rec)
            bag_writer.write_bag(self.folder.imitation_bag_path, rec.recorded(), self.record, custom)
        self.folder.write_imitation(info)

    def _settle(self, rec: TrialRecording, answered: int | None) -> None:
        """Keep recording after stop until what was sent before it has arrived. In lockstep the
        controller's stop answer says how many samples it answered: wait for that many commands
        and the sample after the last one, then for ``settle_time`` of quiet (late events). With a
        driver that streams on (realtime), record ``settle_time`` more."""
        settle = self.p("settle_time")
        t_stop = time.monotonic()
        if self.mode != "lockstep":
            time.sleep(settle)
            return
        limit = t_stop + max(5.0, 20 * settle)
        while not self.stop_event.is_set():
            now = time.monotonic()
            if now > limit:
                return
            complete = answered is None or (
                rec.commands >= answered and rec.samples_since_start() >= answered + 1)
            if complete and now - rec.last_add >= settle:
                return
            time.sleep(min(settle, 0.005) or 0.001)

    def write_bag(self, req: TrialRequest, rec: TrialRecording, status: DiagnosticStatus,
                  custom: dict[str, str]) -> Path | None:
        if not self.record:
            return None
        msgs = rec.recorded()
        if contract.TRIALS in self.record:
            msgs.append((contract.TRIALS, rec.clock_ns, bytes(serialize_message(status))))
        return bag_writer.write_bag(self.folder.bag_path(req.trial), msgs, self.record, custom)

    # the run
    def learn(self) -> dict[str, Any]:
        log = self.get_logger()
        program = self._initial_program()
        if program is not None:
            # A folder made with another configuration is refused before waiting for the graph.
            self._create_folder(program)
        warm_up(self.world.task)
        self.wait_for_graph(imitation=program is None)
        mode = self.mode = self.driver_mode()
        log.info(f"run {self.p('run')}: driver mode {mode}, recording "
                 f"{', '.join(self.record) if self.record else 'nothing'}, "
                 f"output {self.folder.path}")
        # A controller still armed by a learner that died mid-trial would drive the next trial's
        # first samples: stop it, and let any command in flight arrive before the first reset.
        self.trigger(self.stop_cli, "stop")
        time.sleep(max(self.p("settle_time"), 0.05))
        if program is None:
            program = self.imitation_over_graph()
            self._create_folder(program)
        done = self.folder.records()
        shaping = ShapingRun(self.schedule, program, self.p("seed"), self.p("run"))
        shaping.replay(done)
        self.folder.truncate_to(done)
        bag_writer.remove_partials(self.folder.path / "bags")
        if done:
            log.info(f"resuming run {shaping.run} at trial {shaping.trial} "
                     f"({len(done)} finished trials in {self.folder.trials_file})")
        t_start = time.monotonic()
        here = 0
        max_trials = self.p("max_trials")
        while not self.stop_event.is_set():
            if max_trials and here >= max_trials:
                break
            req = shaping.ask()
            if req is None:
                break
            t_trial = time.monotonic()
            result, rec = self._with_retries(req)
            payload, lifted_before = req.payload, shaping.lifted_here
            record = shaping.tell(req, result)
            record.update({"t0_ns": rec.stream.t0_ns, "samples": rec.samples_since_start(),
                           "lost_messages": rec.missing,
                           "noise_seed": self.noise.seed + req.trial if self.noise.enabled else None,
                           "wall_time": time.monotonic() - t_trial})
            extra = {"t0_ns": rec.stream.t0_ns, "mode": mode,
                     "noise_seed": self.noise.seed + req.trial}
            status = status_of(req, record, extra)
            custom = self._bag_custom_data(req.trial, req.payload, req.phase, SensorNoise(
                self.noise.q_std, self.noise.qd_std, self.noise.seed + req.trial), rec)
            self.write_bag(req, rec, status, custom)
            self.trials_pub.publish(status)
            self.folder.append(record)
            here += 1
            if self.p("verbose"):
                log.info(f"trial {req.trial}: {req.payload:g} kg {req.phase} -> {result.outcome}, "
                         f"cost {result.cost:.3f}")
            if rec.missing:
                log.warning(f"trial {req.trial}: judged with {rec.missing} messages lost in transport")
            if shaping.payload != payload or shaping.finished:
                dt = time.monotonic() - t_start
                log.info(f"run {shaping.run} trial {shaping.trial:6d}  payload {payload:5.2f} kg  "
                         f"{'lifted' if lifted_before or result.success else 'FAILED'}  "
                         f"best cost {record['best_cost']:7.2f} Nm*s  "
                         f"{here / dt if dt > 0 else 0.0:6.2f} trials/s")
        summary = shaping.summary()
        summary.update({"wall_time": time.monotonic() - t_start, "trials_this_session": here,
                        "evaluator": "ros_graph", "mode": mode})
        if shaping.finished:
            self.folder.write_summary(summary)
            log.info(f"learned: max payload {shaping.max_payload} kg after {shaping.trial} trials "
                     f"({shaping.end_reason}), best cost {summary['best_cost']:.3f} Nm*s at the "
                     f"last payload, {summary['wall_time']:.1f} s in this session; bags in "
                     f"{self.folder.path / 'bags'}")
        return summary

    def _initial_program(self) -> MotorProgram | None:
        """A resumed run's initial program (from its config.json), the in-process imitation's, or
        None: the imitation trial is still to run over the graph."""
        saved = self.folder.saved_config()
        if saved is not None and "initial_program" in saved:
            self.get_logger().info(f"initial motor program from {self.folder.config_file} (the "
                                   f"imitation trial is not repeated on resume)")
            return MotorProgram.from_json(saved["initial_program"])
        if self.p("imitation") == "in_process":
            # What an earlier, unfinished start over the graph left is not this run's.
            self.folder.remove_imitation()
            return imitation_program(self.world)
        return None

    def _create_folder(self, program: MotorProgram) -> None:
        noise = self.noise if self.noise.enabled else None
        config = run_config(self.world, self.schedule, self.p("seed"), program, noise)
        config["evaluator"] = "ros_graph"
        self.folder.create(config)

    def _with_retries(self, req: TrialRequest) -> tuple[TrialResult, TrialRecording]:
        tries = self.p("trial_retries") + 1
        for i in range(tries):
            try:
                return self.run_trial(req)
            except LearnerError as e:
                if i + 1 >= tries:
                    if isinstance(e, LostSamples):
                        return e.judged         # judged as recorded; the record counts the loss
                    raise
                self.get_logger().warning(f"{e}; retrying trial {req.trial} ({i + 1}/{tries - 1})")
        raise AssertionError("unreachable")


def main(args: list[str] | None = None) -> int:
    rclpy.init(args=sys.argv if args is None else args,
               signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    stop = threading.Event()

    def on_signal(_signum: int, _frame: object) -> None:
        stop.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    node: Learner | None = None
    executor = SingleThreadedExecutor()
    spinner: threading.Thread | None = None
    code = 0
    try:
        try:
            node = Learner(stop)
            executor.add_node(node)
            spinner = threading.Thread(target=executor.spin, name="learner-executor", daemon=True)
            spinner.start()
            node.learn()
        except (ConfigError, ValueError, ParameterException) as e:
            print(f"learner: error: {e}", file=sys.stderr)
            code = 2
    except Interrupted:
        pass
    except LearnerError as e:
        if node is not None:
            node.get_logger().error(str(e))
        code = 1
    finally:
        if node is not None and stop.is_set():
            node.get_logger().info("interrupted; finished trials are in "
                                   f"{node.folder.trials_file}")
        executor.shutdown(timeout_sec=1.0)
        if spinner is not None:
            spinner.join(timeout=2.0)
        if node is not None:
            node.close()
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    raise SystemExit(main())

