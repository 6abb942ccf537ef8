"""An rclpy client for the node tests: the services and parameter services of the driver and
the controller, a publisher for each side of the contract, and a recorder that takes every
message of the judged topics from its own wait set (so it keeps up with lockstep).

It runs in the test process on its own rclpy Context, on the test's ROS_DOMAIN_ID."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.srv import GetParameters, SetParameters, SetParametersAtomically
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, Header
from std_srvs.srv import Trigger

from weightlift_ros.model.world import Task, World
from weightlift_ros.nodes import hot, qos
from weightlift_ros.nodes.recorder import READER_DEPTH
from weightlift_ros.rosio import cdr, contract
from weightlift_ros.sim.judge import TrialResult, judge_stream

# the arm's joints, as config/arm.yaml names them
JOINT_NAMES = World.load().arm.joint_names

@dataclass
class Stream:
    """Decoded samples (in arrival order), the driver's events and the trial start."""

    stamps: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    effort: np.ndarray
    events: list[tuple[int, str]]
    t0_ns: int | None

    def from_t0(self) -> Stream:
        """The samples from t0 on, each stamp once (lockstep re-publishes sample 0)."""
        assert self.t0_ns is not None
        keep, seen = [], set()
        for i, s in enumerate(self.stamps):
            if s >= self.t0_ns and s not in seen:
                keep.append(i)
                seen.add(int(s))
        k = np.array(keep, dtype=int)
        return Stream(self.stamps[k], self.q[k], self.qd[k], self.effort[k], self.events, self.t0_ns)


class GraphClient:
    TOPICS = (contract.JOINT_STATES, contract.DIAGNOSTICS, contract.TRIAL_START, contract.COMMANDS)

    def __init__(self, domain: int, name: str = "test_client", publishers: bool = True) -> None:
        """``publishers=False`` beside a learner: it refuses a second command or joint state
        publisher (one graph per domain and namespace)."""
        self.started_with: dict[str, Any] = {}     # what a fixture read when the node came up
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.group = hot.HotCallbackGroup()
        types = (JointState, DiagnosticArray, Header, Float64MultiArray)
        # Reader queues as deep as the learner's recorder: a lockstep graph runs several times
        # faster than real time, and this test process can stall for longer than the writers'
        # 1000-sample history lasts (a lost sample would fail a bit-for-bit comparison).
        profiles = (qos.profile(contract.JOINT_STATES, READER_DEPTH),
                    qos.profile(contract.DIAGNOSTICS, READER_DEPTH), qos.TRIAL_START_QOS,
                    qos.profile(contract.COMMANDS, READER_DEPTH))
        self.subs = [self.node.create_subscription(t, topic, lambda _m: None, q,
                                                   callback_group=self.group, raw=True)
                     for t, topic, q in zip(types, self.TOPICS, profiles, strict=True)]
        self.hot = hot.HotSubscriptions(self.node, self.subs, self.group)
        self.lock = threading.Lock()
        self.messages: dict[str, list[tuple[int, bytes]]] = {t: [] for t in self.TOPICS}
        if publishers:
            self.cmd_pub = self.node.create_publisher(Float64MultiArray, contract.COMMANDS,
                                                      qos.COMMANDS_QOS)
            self.js_pub = self.node.create_publisher(JointState, contract.JOINT_STATES,
                                                     qos.JOINT_STATES_QOS)
        self._stop = threading.Event()
        self._spin = threading.Thread(target=self._spin_main, daemon=True)
        self._rec = threading.Thread(target=self._record_main, daemon=True)
        self._spin.start()
        self._rec.start()

    # --- threads ------------------------------------------------------------------------
    def _spin_main(self) -> None:
        while not self._stop.is_set() and self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # noqa: BLE001 - shutting down
                return

    def _record_main(self) -> None:
        while not self._stop.is_set():
            self.hot.wait(50_000_000)
            now = time.monotonic_ns()
            for i, topic in enumerate(self.TOPICS):
                while (b := self.hot.take(i)) is not None:
                    with self.lock:
                        self.messages[topic].append((now, b))

    def close(self) -> None:
        self._stop.set()
        self.hot.wake()
        self._rec.join(2.0)
        self._spin.join(2.0)
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)

    # --- services and parameters --------------------------------------------------------
    def _call(self, srv_type: Any, name: str, request: Any, timeout: float = 30.0) -> Any:
        cli = self.node.create_client(srv_type, name)
        try:
            if not cli.wait_for_service(timeout_sec=timeout):
                raise TimeoutError(f"service {name} not available")
            fut = cli.call_async(request)
            deadline = time.monotonic() + timeout
            while not fut.done():
                if time.monotonic() > deadline:
                    raise TimeoutError(f"service {name} did not answer")
                time.sleep(0.002)
            return fut.result()
        finally:
            self.node.destroy_client(cli)

    def trigger(self, name: str, timeout: float = 30.0) -> Trigger.Response:
        res: Trigger.Response = self._call(Trigger, name, Trigger.Request(), timeout)
        return res

    def reset(self, timeout: float = 30.0) -> int:
        res = self.trigger("/arm_simulator/reset", timeout)
        assert res.success, res.message
        assert res.message.startswith("t0_ns="), res.message
        return int(res.message.split("=", 1)[1])

    def set_params(self, node: str, values: dict[str, Any]) -> list[tuple[bool, str]]:
        req = SetParameters.Request(parameters=[_param(k, v) for k, v in values.items()])
        res = self._call(SetParameters, f"/{node}/set_parameters", req)
        return [(r.successful, r.reason) for r in res.results]

    def set_params_atomically(self, node: str, values: dict[str, Any]) -> tuple[bool, str]:
        req = SetParametersAtomically.Request(parameters=[_param(k, v) for k, v in values.items()])
        res = self._call(SetParametersAtomically, f"/{node}/set_parameters_atomically", req)
        return bool(res.result.successful), str(res.result.reason)

    def get_params(self, node: str, names: Iterable[str]) -> dict[str, Any]:
        names = list(names)
        res = self._call(GetParameters, f"/{node}/get_parameters", GetParameters.Request(names=names))
        return {n: Parameter.from_parameter_msg(ParameterMsg(name=n, value=v)).value
                for n, v in zip(names, res.values, strict=True)}

    def wait_for(self, cond: Callable[[], Any], timeout: float, what: str,
                 interval: float = 0.005) -> Any:
        deadline = time.monotonic() + timeout
        while True:
            v = cond()
            if v:
                return v
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out after {timeout} s waiting for {what}")
            time.sleep(interval)

    # --- recorded messages --------------------------------------------------------------
    def clear(self) -> None:
        with self.lock:
            for v in self.messages.values():
                v.clear()

    def raw(self, topic: str) -> list[tuple[int, bytes]]:
        with self.lock:
            return list(self.messages[topic])

    def samples(self) -> Stream:
        reader = cdr.JointStateReader(JOINT_NAMES)
        rows = []
        for _, b in self.raw(contract.JOINT_STATES):
            stamp = reader.read(b)
            rows.append((stamp, reader.q.copy(), reader.qd.copy(), reader.effort.copy()))
        starts = [cdr.read_header_stamp(b) for _, b in self.raw(contract.TRIAL_START)]
        return Stream(np.array([r[0] for r in rows], dtype=np.int64),
                      np.array([r[1] for r in rows]).reshape(-1, 3),
                      np.array([r[2] for r in rows]).reshape(-1, 3),
                      np.array([r[3] for r in rows]).reshape(-1, 3),
                      self.events(), starts[-1] if starts else None)

    def diagnostics(self) -> list[DiagnosticArray]:
        return [deserialize_message(b, DiagnosticArray) for _, b in self.raw(contract.DIAGNOSTICS)]

    def statuses(self, name: str = contract.DRIVER_STATUS) -> list[dict[str, str]]:
        out = []
        for m in self.diagnostics():
            for s in m.status:
                if s.name == name:
                    d = {kv.key: kv.value for kv in s.values}
                    d["_message"] = s.message
                    d["_level"] = str(s.level[0] if isinstance(s.level, bytes) else s.level)
                    out.append(d)
        return out

    def events(self) -> list[tuple[int, str]]:
        """The judge's rule: every status with a non-empty ``event`` key, whatever its name."""
        return [e for m in self.diagnostics() for e in contract.events_in(m.status)]

    def commands(self) -> list[np.ndarray]:
        return [cdr.read_command(b).copy() for _, b in self.raw(contract.COMMANDS)]

    def judge(self, task: Task) -> TrialResult | None:
        s = self.samples()
        if s.t0_ns is None:
            return None
        s = s.from_t0()
        assert s.t0_ns is not None
        return judge_stream(task, s.t0_ns, s.stamps, s.q, s.qd, s.effort, s.events)

    # --- publishing ---------------------------------------------------------------------
    def send_command(self, values: list[float]) -> None:
        self.cmd_pub.publish(Float64MultiArray(data=[float(v) for v in values]))

    def send_sample(self, stamp_ns: int, q: Any, qd: Any, effort: Any = (0.0, 0.0, 0.0),
                    names: tuple[str, ...] = JOINT_NAMES) -> None:
        m = JointState(name=list(names), position=[float(x) for x in q],
                       velocity=[float(x) for x in qd], effort=[float(x) for x in effort])
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        self.js_pub.publish(m)


def _param(name: str, value: Any) -> ParameterMsg:
    return Parameter(name, value=value).to_parameter_msg()


def run_graph_trial(client: GraphClient, task: Task, payload: float,
                    policy: dict[str, Any] | None = None, noise: tuple[float, float, int] = (0.0, 0.0, 0),
                    timeout: float = 60.0) -> tuple[TrialResult, Stream]:
    """One trial the way the learner runs it (docs/interfaces.md): stop, driver parameters,
    reset, policy, start, judge the recorded streams until decided, stop."""
    assert client.trigger("/motor_program/stop").success
    results = client.set_params("arm_simulator", {"payload_mass": float(payload),
                                                  "noise_q_std": float(noise[0]),
                                                  "noise_qd_std": float(noise[1]),
                                                  "noise_seed": int(noise[2])})
    assert all(ok for ok, _ in results), results
    t0_reset = client.reset()
    if policy is not None:
        ok, reason = client.set_params_atomically("motor_program", policy)
        assert ok, reason
    client.clear()
    assert client.trigger("/motor_program/start_trial").success
    result = client.wait_for(lambda: client.judge(task), timeout, "the trial to be decided", 0.05)
    assert client.trigger("/motor_program/stop").success
    stream = client.samples().from_t0()
    # lockstep: the re-published sample 0 is t = 0
    assert stream.t0_ns == t0_reset, (stream.t0_ns, t0_reset)
    return result, stream
