"""The driver adapter (node ``arm_simulator``, docs/interfaces.md "A bare arm and its adapter"):
makes an arm that offers only what ros2_control offers - ``/joint_states`` from a
joint_state_broadcaster and ``/effort_controller/commands`` of an effort controller - into the
full driver contract, beside it on the same topics:

- ``~/reset``: a homing move to ``task.start`` (:class:`weightlift_ros.sim.homing.HomingMove`:
  brake, retrace the joint path the arm took since the last reset - kept here from every sample,
  :class:`~weightlift_ros.sim.homing.JointPath` - and settle, by a PD in joint acceleration
  through the arm's inverse dynamics, one command answering each new sample), done when every
  joint has stayed within the homing tolerance for ``homing_hold`` s of arm time; the answer
  names the sample at which it was done as t0. It answers ``success = false`` with why when no
  way back keeps ``homing_clearance`` within the torque limit (found once the arm is braked,
  before it moves off: its last command holds it there), when the arm does not get there
  within ``homing_timeout`` s of arm time, when no sample comes for ``sample_timeout`` s, or
  when the payload asked for is not the one mounted. Where the move itself fails (no way back,
  or not there in time: a person would step in either way) and ``operator_node`` names a
  simulator standing in for the operator (:mod:`weightlift_ros.nodes.stand_in`), that node puts
  the arm at the start, as a person would by hand, and the reset homes again from there (its
  answer that move's); a warning names why, and the reset event counts it
  (``placed``, ``operator_placements``).
- the events: every new sample after a reset is judged against the one before it with the
  simulator's own rule (``sim.geometry.step_event`` over the arena, ``sim.events`` names), the
  first event latched until the next reset. The adapter cannot take the torque off the arm: the
  learner stopping the controller does (and on hardware the arm's own safety stop).
- the parameters: ``payload_mass`` is the payload the learner asks for. A real arm cannot change
  it: unless ``operator_node`` names a stand-in for the operator (the bare simulator), a reset
  after a change fails, telling the operator to mount it and set ``mounted_payload``. The noise
  parameters are accepted and ignored.
- lockstep (``mode``): a bare lockstep arm steps once per command and re-publishes its newest
  sample every 50 ms while nobody answers it. The homing move answers each sample newer than the
  last one it answered and seen after the reset began: the arm re-publishes only unanswered
  samples, so no sample is answered twice (two answers to one sample would keep a second command
  in flight, which would step the arm past t0 after the move ended). t0 is the sample homing
  ended on, left unanswered for the controller. In realtime each new sample is answered as it
  comes (the command then lags it by a step or more, which this law tolerates).

The samples are served off the executor (:class:`~weightlift_ros.nodes.hot.HotSubscriptions`,
as the controller's): a homing move is thousands of lockstep round trips, and through an rclpy
executor each cost about 5 ms here (a reset took minutes). In lockstep, under the adapter's own
Fast DDS profile, they are served in the DDS receive thread as each arrives: a homing step took
0.68-0.75 ms there against 0.76-0.85 ms through the wait set's thread (this shared VM, 6 resets
each, back to back); in realtime, or under another profile, by a thread of its own (why: at the
subscription). Services and parameters stay on the executor.
"""

from __future__ import annotations

import sys
import threading
import time
from dataclasses import replace
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import SetParametersResult
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.duration import Duration
from rclpy.executors import MultiThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from weightlift_ros.driver import status
from weightlift_ros.driver.status import Status
from weightlift_ros.model.errors import ConfigError
from weightlift_ros.model.units import (
    DERIVED_SEED_RANGE,
    NOISE_STD_RANGE,
    PAYLOAD_RANGE,
    range_error,
)
from weightlift_ros.nodes import dds_profile, descriptors, diagnostics, hot, qos, runner
from weightlift_ros.nodes.defaults import Defaults, graph_world
from weightlift_ros.nodes.errors import StartupError
from weightlift_ros.nodes.stand_in import StandIn
from weightlift_ros.rosio import cdr, contract, errors
from weightlift_ros.sim.dynamics import step_inplace
from weightlift_ros.sim.events import EVENT_NONE, event_name
from weightlift_ros.sim.geometry import step_event
from weightlift_ros.sim.homing import HomingMove, HomingSpec, homing_torque
from weightlift_ros.sim.pathtime import Profile
from weightlift_ros.sim.retrace import JointPath, line_hold_torque, plan_retrace

ADAPTER = "driver_adapter"          # its section in config/nodes.yaml; the node is the driver

# name: (lo, hi, description); values: config/nodes.yaml, section driver_adapter.
FLOAT_PARAMS: dict[str, tuple[float, float, str]] = {
    contract.PAYLOAD_MASS: (*PAYLOAD_RANGE, "kg, the payload the next ~/reset must have mounted"),
    "mounted_payload": (*PAYLOAD_RANGE, "kg, the payload on the arm now (the operator sets it "
                                        "after mounting one; set by the adapter with operator_node)"),
    contract.NOISE_Q_STD: (*NOISE_STD_RANGE, "rad, sensor noise on the measured angles"),
    contract.NOISE_QD_STD: (*NOISE_STD_RANGE, "rad/s, sensor noise on the measured velocities"),
    "homing_frequency": (0.1, 100.0, "rad/s, omega of the homing move's error dynamics"),
    "homing_damping": (0.1, 10.0, "zeta of the homing move's error dynamics (1: critical)"),
    "homing_speed": (0.01, 20.0, "rad/s, the largest joint speed the homing move asks for"),
    "homing_acceleration": (0.1, 100.0, "rad/s^2, the largest joint acceleration the homing "
                                        "move's retrace asks for"),
    "homing_clearance": (0.0, 0.5, "m, the clearance to every obstacle and between links 1 and 3 "
                                   "that each line of the homing move's retrace keeps"),
    "homing_position_tolerance": (1e-6, 1.0, "rad, every |q_j - start_j| within it at the end"),
    "homing_velocity_tolerance": (1e-6, 10.0, "rad/s, every |qd_j| within it at the end"),
    "homing_hold": (0.0, 10.0, "s of arm time the arm stays inside the tolerances before t0"),
    "homing_timeout": (0.01, 600.0, "s of arm time before a homing move fails"),
    "homing_quiet": (0.0, 10.0, "s (wall clock), lockstep: the arm waits this long on its newest "
                                "sample before the homing move answers it"),
    "sample_timeout": (0.1, 600.0, "s (wall clock) without a new sample before a reset fails"),
}

# When a new value takes effect (ros2 param describe shows it): each of FLOAT_PARAMS is read when
# a ~/reset starts or during its homing move; the noise parameters the learner sets each trial
# are accepted and ignored.
AT_RESET = "a new value takes effect at the next ~/reset"
IGNORED = ("accepted and ignored, so it takes effect never: a real arm's noise is its own "
           "(the learner sets it every trial)")
TAKES_EFFECT = {contract.NOISE_Q_STD: IGNORED, contract.NOISE_QD_STD: IGNORED,
                "mounted_payload": "a new value takes effect at once (the next ~/reset checks it)"}

IDLE, HOMING = "idle", "homing"


class DriverAdapter(runner.HotNode):
    def __init__(self) -> None:
        super().__init__(contract.DRIVER_NODE)
        try:
            d = Defaults(ADAPTER)
            for name, (lo, hi, text) in FLOAT_PARAMS.items():
                self.declare_parameter(name, float(d[name]), descriptors.float_descriptor(
                    f"{text}; {TAKES_EFFECT.get(name, AT_RESET)}", lo, hi))
            self.declare_parameter(contract.NOISE_SEED, int(d[contract.NOISE_SEED]),
                                   descriptors.int_descriptor(f"seed; {IGNORED}",
                                                              *DERIVED_SEED_RANGE))
            self.declare_parameter(contract.MODE, str(d[contract.MODE]),
                                   descriptors.string_descriptor(
                                       "the bare arm's mode (lockstep: t0 is re-published)", True,
                                       contract.MODES))
            self.declare_parameter(contract.OPERATOR_NODE, str(d[contract.OPERATOR_NODE]),
                                   descriptors.string_descriptor(
                "a simulator standing in for the operator: its payload_mass parameter mounts the "
                "payload, its ~/place_at_start puts the arm at the start where homing cannot; "
                "empty: a real arm, a person does both", True))
            for name in ("arm_file", "arena_file"):
                self.declare_parameter(name, str(d[name]), descriptors.string_descriptor(
                    "parameter file (path, or name in the package's config folder)", True))
            self.world = graph_world(str(self.get_parameter("arm_file").value),
                                     str(self.get_parameter("arena_file").value))
        except ConfigError as e:
            raise StartupError(str(e)) from None
        self.mode = str(self.get_parameter(contract.MODE).value)
        if self.mode not in contract.MODES:
            raise StartupError(f"mode: expected one of {', '.join(contract.MODES)}, got "
                               f"{self.mode!r}")
        self.add_on_set_parameters_callback(self._on_set)
        # Read per sample: kept here, updated on every accepted set.
        self._prm = {name: float(self.get_parameter(name).value) for name in FLOAT_PARAMS}
        self.add_post_set_parameters_callback(self._after_set)
        arm = self.world.arm
        self._model = arm.packed()
        self._arena = self.world.arena.packed()
        self._start = np.array(self.world.task.start, dtype=np.float64)
        self._scratch = np.zeros(3)
        self._reader = cdr.JointStateReader(arm.joint_names)
        self._command = cdr.CommandWriter()
        # Compiled now, not in the first sample's loop (seconds on a loaded machine, longer than
        # sample_timeout): the formulas the samples use, on the arrays they get.
        step_event(self._model, self._arena, self._start, self._start, self._scratch)
        homing_torque(self._model, self._start, self._scratch, self._scratch, self._start,
                      self._scratch, 1.0, 1.0, 1.0, 0.0, arm.torque_limit, self._command.data)
        # the arm's path since the last reset, which the next reset retraces (from the first
        # sample until then); its margin is read at start-up (homing_clearance, read-only use)
        self._path = JointPath(self._model, self._arena, self._prm["homing_clearance"])
        self._path.restart(self._start)     # compiles the path's formulas, and the plan's:
        plan_retrace(self._model, self._arena, self._path.points(), self._start, self._start,
                     self._path.margin, 0.0, arm.torque_limit)
        line_hold_torque(self._model, self._start, self._start, 1.0, 0.0, self._scratch)
        Profile(self._model, np.array([self._start, self._start + 0.02]), 1.0, 1.0, 0.0,
                arm.torque_limit)
        step_inplace(self._model, arm.integrator_code, arm.step, self._scratch.copy(),
                     self._scratch.copy(), self._scratch, 0.0)
        self._path_started = False

        self._phase = IDLE
        self._move: HomingMove | None = None
        self._last_stamp = -1
        self._last_q = np.zeros(3)
        self._last_wall = 0.0               # wall time of the newest sample or copy
        self._new_wall = 0.0                # wall time the newest stamp first came
        self._have_prev = False             # a sample since the reset to judge the next against
        self._latched: str | None = None
        self._stops = 0                     # protective-stop events sent
        self._resets = 0
        self._answered = -1                 # stamp of the newest sample the homing answered
        self._placing = False               # the stand-in places the arm: samples ignored
        self._placed_at = -1                # and then the ones older than its first there
        self._placements = 0
        self._placed = threading.Event()    # a sample from the placed arm began its path
        self._homed = threading.Event()

        rel = contract.relative
        self.cmd_pub = self.create_publisher(Float64MultiArray, rel(contract.COMMANDS),
                                             qos.COMMANDS_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, rel(contract.DIAGNOSTICS),
                                              qos.DIAGNOSTICS_QOS)
        self.hot_group = hot.HotCallbackGroup()
        self.js_sub = self.create_subscription(JointState, rel(contract.JOINT_STATES),
                                               lambda _m: None, qos.JOINT_STATES_QOS,
                                               callback_group=self.hot_group, raw=True)
        # Lockstep: served in the DDS receive thread. Not in realtime: a homing plan takes that
        # thread for a while, the arm's samples meanwhile wait in the socket, and after it they
        # came one by one, each looking newest - the law answered a backlog of stale samples
        # and wound the arm up (22.6 rad off, a realtime test under load); through the wait
        # set the backlog is in the subscription's queue, and only its newest is answered.
        # Nor under another profile than the adapter's: without its 10 ms heartbeat, commands
        # published from the DDS thread were not acknowledged within sample_timeout (4 of 4
        # resets waited out 5 s; 0 of 4 through the wait set, Fast DDS's 3 s heartbeat).
        self.hot = hot.HotSubscriptions(
            self, [self.js_sub], self.hot_group,
            dds_thread=self.mode == "lockstep" and dds_profile.in_use(dds_profile.ADAPTER_PROFILE))
        self.create_service(Trigger, contract.private(contract.RESET_SERVICE), self._on_reset,
                            callback_group=MutuallyExclusiveCallbackGroup())
        name = str(self.get_parameter(contract.OPERATOR_NODE).value)
        self.operator = StandIn(self, name, lambda: self.p("sample_timeout")) if name else None
        self.loop = hot.HotThread("driver_adapter sample loop", self._loop, self.hot,
                                  self.get_logger(), serve=self._serve)
        # the samples' state, against ~/reset's: whichever thread serves the samples holds it
        self._lock = self.loop.lock
        self.loop.start(0)
        self.get_logger().info(
            f"adapter up ({self.mode}): homing to {self._start.tolist()}, operator: "
            f"{self.operator.node if self.operator else 'a person'}")

    def p(self, name: str) -> Any:
        return self._prm[name] if name in self._prm else self.get_parameter(name).value

    def _after_set(self, params: list[Parameter]) -> None:
        for prm in params:
            if prm.name in self._prm:
                self._prm[prm.name] = float(prm.value)

    def _on_set(self, params: list[Parameter]) -> SetParametersResult:
        for prm in params:
            if prm.name in FLOAT_PARAMS:
                lo, hi, _ = FLOAT_PARAMS[prm.name]
                err = range_error(prm.name, prm.value, lo, hi)
                if err:
                    return descriptors.rejected(err)
        return descriptors.accepted()

    # --- samples (the DDS receive thread, or the loop's) ----------------------------------
    def _loop(self) -> None:
        hot, stop, lock = self.hot, self.loop.stop, self.loop.lock
        while not stop.is_set():
            hot.wait(200_000_000)
            with lock:
                self._serve()

    def _serve(self) -> None:
        """The samples waiting, each judged or answered (under the loop's lock, in the DDS
        receive thread as a sample arrives or in the loop's)."""
        hot = self.hot
        b = hot.take(0)
        while b is not None:
            nxt = hot.take(0)
            if nxt is not None and self._phase == HOMING and self.mode != "lockstep":
                # a realtime arm's backlog (the plan took a while): homing answers the
                # newest sample only - an old one's command would land many steps late
                b = nxt
                continue
            self._on_sample(b)
            b = nxt

    def _on_sample(self, b: bytes) -> None:
        # (the caller holds the loop's lock)
        try:
            stamp = self._reader.read(b)
        except errors.CdrError as e:
            self.get_logger().warn(f"undecodable /joint_states sample ({e})",
                                   throttle_duration_sec=1.0)
            return
        if self._placing or stamp < self._placed_at:
            return      # the operator's stand-in puts the arm at the start: a jump, not a motion
        now = time.monotonic()
        q, qd = self._reader.q, self._reader.qd
        if stamp > self._last_stamp:
            self._new_wall = now
        move = self._move
        if self._phase == HOMING and move is not None:
            # lockstep: the first answer only once the arm has waited on its newest sample
            # for homing_quiet (it re-publishes it meanwhile): a command the controller sent
            # before its stop is applied first, and the sample is not answered twice.
            if stamp > self._answered and (
                    move.first is not None or self.mode != "lockstep"
                    or (stamp == self._last_stamp
                        and now - self._new_wall >= self.p("homing_quiet"))):
                tau = move.answer(stamp, q, qd)
                if tau is None:
                    self._phase = IDLE
                    self._latched = None
                    if move.homed_at is not None:
                        self._path.restart(q, qd)   # the next trial's path from t0
                    self._homed.set()
                else:
                    self._command.data[:] = tau
                    self.cmd_pub.publish(self._command.serialized())
                    self._answered = stamp
        elif stamp <= self._last_stamp:
            return      # a re-published copy: judged once
        else:
            if not self._path_started:      # no reset yet, or placed: the path from here
                self._path.restart(q, qd)
                self._path_started = True
                self._placed.set()
            self._path.add(q, qd)
            if self._have_prev and self._latched is None:
                code = step_event(self._model, self._arena, self._last_q, q, self._scratch)
                if code != EVENT_NONE:
                    self._latched = event_name(code, self.world.arena.names)
                    self._stops += 1
                    self._event(status.protective_stop_event(self._latched, stamp, self._stops),
                                stamp)
        self._last_stamp = max(stamp, self._last_stamp)
        self._last_q[:] = q
        self._last_wall = now
        self._have_prev = self._phase == IDLE

    # --- ~/reset --------------------------------------------------------------------------
    def _on_reset(self, _req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        wall = time.monotonic()
        why = self._mount_payload()
        move: HomingMove | None = None
        mounted = time.monotonic()
        placed = False
        if not why:
            move, why = self._home_now()
            if move.ended and why and self.operator is not None:
                # what no homing law can do on this arm, the operator does by hand
                why = self._place(why)
                if not why:
                    placed = True
                    move, why = self._home_now()
        homed = time.monotonic()
        if why:
            res.success, res.message = False, f"reset failed: {why}"
            self.get_logger().warn(res.message)
            return res
        assert move is not None and move.homed_at is not None and move.first is not None
        t0 = move.homed_at
        # Every homing command delivered before the answer: none lands in the next trial's
        # recording (the learner counts one command per sample from t0 on).
        if not self.cmd_pub.wait_for_all_acked(Duration(seconds=self.p("sample_timeout"))):
            self.get_logger().warn("homing commands not acknowledged by every reader in time")
        self._resets += 1
        homing = {"homing_steps": move.answered, "homing_arm_s": round((t0 - move.first) * 1e-9, 3),
                  "homing_wall_s": round(homed - mounted, 3),
                  "reset_wall_s": round(time.monotonic() - wall, 3),
                  "placed": placed, "operator_placements": self._placements}
        self.get_logger().debug(f"homed: {homing}")
        self._event(status.reset_event(t0, self._resets, **homing), t0)
        res.success, res.message = True, contract.reset_answer(t0)
        return res

    def _mount_payload(self) -> str:
        """'' once the payload asked for is on the arm, else why not."""
        want, mounted = float(self.p(contract.PAYLOAD_MASS)), float(self.p("mounted_payload"))
        if want == mounted:
            return ""
        if self.operator is None:
            why = (f"payload {want:g} kg requested, the arm carries {mounted:g} kg: an operator "
                   f"must mount it, then set {contract.DRIVER_NODE} mounted_payload:={want:g}")
            self._event(Status(contract.DRIVER_STATUS, status.WARN, f"operator: {why}",
                               {"payload_mass": want, "mounted_payload": mounted}),
                        self._last_stamp)
            return why
        if why := self.operator.mount(want):
            return why
        self.set_parameters([Parameter("mounted_payload", Parameter.Type.DOUBLE, want)])
        return ""

    def _place(self, why: str) -> str:
        """'' once the operator's stand-in has put the arm at the start (after homing failed,
        ``why``) and a sample from there has begun the arm's path afresh, else why not."""
        assert self.operator is not None
        with self._lock:
            self._placing = True
            self._placed.clear()
        t0, failed = -1, "no answer"
        try:
            t0, failed = self.operator.place_at_start()
        finally:
            with self._lock:
                self._placing = False
                if not failed:
                    # the samples from t0 on (a lockstep arm re-publishes t0; a realtime arm's
                    # path begins at its first after the answer) begin the path afresh
                    self._placed_at, self._path_started, self._have_prev = t0, False, False
        if failed:
            return f"{why}; and the operator's stand-in did not place the arm: {failed}"
        self._placements += 1
        self.get_logger().warn(f"operator: {why}; {self.operator.node} {contract.PLACED} "
                               f"({self._placements} so far)")
        if not self._placed.wait(self.p("sample_timeout")):
            return f"no /joint_states sample for {self.p('sample_timeout'):g} s after placing"
        return ""

    def _spec(self) -> HomingSpec:
        # the clearance the path was built with (homing_clearance is read at start-up only)
        return replace(HomingSpec.from_parameters(self.p), clearance=self._path.margin)

    def _home_now(self) -> tuple[HomingMove, str]:
        # The law's model carries the payload on the arm (the one just mounted).
        move = HomingMove(self.world.arm, self.world.task.start, self.p("mounted_payload"),
                          self._spec(), self.world.arena, self._path)
        with self._lock:
            self._homed.clear()
            self._move = move
            self._phase = HOMING
            self._have_prev = False
        limit = self.p("sample_timeout")
        since = time.monotonic()
        while not self._homed.wait(0.05):
            with self._lock:
                if move.ended:
                    break
                quiet = time.monotonic() - max(self._last_wall, since)
                if quiet > limit:
                    self._phase = IDLE
                    self._move = None
                    return move, f"no /joint_states sample for {limit:g} s while homing"
        with self._lock:
            self._move = None
            return move, move.why

    def _event(self, event: Status, stamp: int) -> None:
        """A status at once, as the simulator's core builds them (driver/status.py)."""
        self.diag_pub.publish(diagnostics.array(stamp, [event]))


def main(args: list[str] | None = None) -> int:
    # The hot thread must get the GIL within 0.2 ms of a sample, not CPython's 5 ms; the reset
    # waits for the samples and for the operator stand-in's answers on other executor threads.
    sys.setswitchinterval(0.0002)
    # its writers' 10 ms heartbeat: a reset waits for its homing commands' acknowledgements,
    # which Fast DDS's periodic 3 s heartbeat otherwise brought (config/fastdds_adapter.xml)
    dds_profile.use_profile(dds_profile.ADAPTER_PROFILE)
    return runner.run_node(DriverAdapter, args, lambda _n: MultiThreadedExecutor(num_threads=3))


if __name__ == "__main__":
    sys.exit(main())
