"""The arm driver (node ``arm_simulator``, docs/interfaces.md): a thin ROS shell over
:class:`weightlift_ros.sim.plant.Plant`, the object the in-process trial steps too.

One thread of its own (the hot loop) owns the plant: it waits on the command subscription, steps,
and publishes ``/joint_states`` and ``/clock``. Services, parameters, the 1 Hz status and the
markers run on the executor; a reset is handed to the hot loop, which performs it between steps.

- ``mode: lockstep``: publish sample k, step once per command received, publish k+1. After a reset
  sample 0 is published again every 5 ms until the first command arrives. While a learner's
  recorder acknowledges on ``/learner/recorded``, a command that would put sample k+1 more than
  ``contract.FLOW_WINDOW`` steps ahead of it is held until the recorder catches up (at most
  ``RECORDER_TIMEOUT_NS``), so the recorder loses nothing however slow it is for a while.
- ``mode: realtime``: steps at 1 kHz against absolute wall-clock deadlines (late ticks are caught
  up and counted), holding the newest valid command; a command older than ``watchdog_timeout``
  is replaced by zero torque.
"""

from __future__ import annotations

import gc
import math
import os
import signal
import sys
import time
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.lifecycle import LifecycleState, TransitionCallbackReturn
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, Header, String
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from weightlift_ros.engine.trial import PlantFactory
from weightlift_ros.model.errors import ConfigError
from weightlift_ros.model.units import (
    DERIVED_SEED_RANGE,
    NOISE_STD_RANGE,
    PAYLOAD_RANGE,
    outside,
    range_error,
)
from weightlift_ros.nodes import descriptors, hot, presence, qos, runner
from weightlift_ros.nodes.defaults import Defaults, graph_world
from weightlift_ros.nodes.errors import StartupError
from weightlift_ros.nodes.markers import ArmMarkers, time_msg
from weightlift_ros.rosio import cdr, contract, errors
from weightlift_ros.rosio.urdf import robot_description
from weightlift_ros.sim.noise import SensorNoise
from weightlift_ros.sim.plant import Plant

REPUBLISH_NS = 5_000_000          # lockstep: sample 0 again every 5 ms until the first command
# a bare arm in lockstep: its newest sample again every 50 ms while nobody answers it. Slower than
# REPUBLISH_NS because a reader that is not the answerer (the adapter while the controller
# drives) queues every copy: at 200 Hz a rclpy executor's per-callback cost let 1000 copies pile
# up ahead of each new sample (5 s a step, measured); at 20 Hz they cost nothing.
BARE_REPUBLISH_NS = 50_000_000
# lockstep: a recorder that acknowledged nothing for this long is given up on for the trial (a
# learner killed mid-trial must not stop the graph); the trial then shows its losses and is retried
RECORDER_TIMEOUT_NS = 5_000_000_000
# realtime: a late loop catches up (the arm moved on under the held command meanwhile, as a real
# arm would), unless it fell this far behind (a suspended process): then it re-anchors.
MAX_LAG_NS = 1_000_000_000
# s after start to look for another graph in this domain and namespace (discovery on localhost
# takes well under a second; the learner checks again before every trial)
STARTUP_LOOK = 2.0
STARTUP_LOOKS = 15
STATS_SIZE = 32768                # step times kept for the rate and jitter figures
STATS_WINDOW = 16384              # at most this many are read, so the writer never laps the reader
PRIORITY_RANGE = (0, 98)          # the other threads of the process run one below

# name: (lo, hi, description); doubles get rclpy range descriptors. Values: config/nodes.yaml.
FLOAT_PARAMS: dict[str, tuple[float, float, str]] = {
    contract.PAYLOAD_MASS: (*PAYLOAD_RANGE,
                            "kg, point mass at the tip; takes effect at the next ~/reset"),
    contract.NOISE_Q_STD: (*NOISE_STD_RANGE, "rad, sensor noise on the measured angles; next ~/reset"),
    contract.NOISE_QD_STD: (*NOISE_STD_RANGE,
                            "rad/s, sensor noise on the measured velocities; next ~/reset"),
    "watchdog_timeout": (0.001, 10.0,
                         "s, realtime: a command older than this is replaced by zero torque"),
    "marker_period": (0.01, 10.0, "s between /arm/markers messages (wall clock)"),
}


def _kv(values: dict[str, Any]) -> list[KeyValue]:
    out = []
    for k, v in values.items():
        if isinstance(v, float):
            text = f"{v:.6g}" if math.isfinite(v) else "nan"
        elif isinstance(v, bool):
            text = "true" if v else "false"
        else:
            text = str(v)
        out.append(KeyValue(key=k, value=text))
    return out


class ArmSimulator(runner.HotLifecycleNode):
    """A managed node (docs/interfaces.md, "Lifecycle"): configure loads the world and the plant
    and creates the interfaces, activate starts the step loop, deactivate stops it with the held
    command zeroed, cleanup releases what configure made. ``autostart`` runs configure and
    activate at construction, so ``ros2 run`` and ``weightlift graph`` need no lifecycle calls."""

    # The arm it drives: the core's Plant; nodes/mujoco_driver.py's subclass puts MuJoCo's here.
    plant_factory: PlantFactory = Plant

    def __init__(self) -> None:
        super().__init__(contract.DRIVER_NODE)
        try:
            d = Defaults(contract.DRIVER_NODE)
            for name, (lo, hi, text) in FLOAT_PARAMS.items():
                self.declare_parameter(name, float(d[name]),
                                       descriptors.float_descriptor(text, lo, hi))
            self._declare_others(d)
        except ConfigError as e:
            raise StartupError(str(e)) from None
        self.add_on_set_parameters_callback(self._on_set)
        self.add_post_set_parameters_callback(self._after_set)
        self.bare = bool(self.get_parameter(contract.BARE).value)
        self.configured = False
        self.active = False
        self.ignored = 0                    # commands that arrived while inactive, discarded
        self._failure = ""                  # why the last configure failed
        if bool(self.get_parameter(contract.AUTOSTART).value):
            if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
                raise StartupError(self._failure or "configure failed")
            if self.trigger_activate() != TransitionCallbackReturn.SUCCESS:
                raise StartupError("activate failed")

    # --- lifecycle transitions ----------------------------------------------------------
    def on_configure(self, _state: LifecycleState) -> TransitionCallbackReturn:
        try:
            self._configure()
        except StartupError as e:
            self._failure = str(e)
            self.get_logger().error(f"configure failed: {e}")
            self._release()
            return TransitionCallbackReturn.FAILURE
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, _state: LifecycleState) -> TransitionCallbackReturn:
        self._activate()
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, _state: LifecycleState) -> TransitionCallbackReturn:
        self._deactivate()
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, _state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, _state: LifecycleState) -> TransitionCallbackReturn:
        self._deactivate()
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, _state: LifecycleState) -> TransitionCallbackReturn:
        self._deactivate()
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def _own(self, entity: Any, destroy: Any) -> Any:
        self._entities.append((entity, destroy))
        return entity

    def _configure(self) -> None:
        self._entities: list[tuple[Any, Any]] = []
        self.mode = str(self.get_parameter(contract.MODE).value)
        if self.mode not in contract.MODES:
            raise StartupError(f"mode: expected one of {', '.join(contract.MODES)}, got "
                                      f"{self.mode!r}")
        try:
            self.world = graph_world(str(self.get_parameter("arm_file").value),
                                    str(self.get_parameter("arena_file").value))
        except ConfigError as e:
            raise StartupError(str(e)) from None
        try:
            robot_description(self.world)    # an arm it cannot describe stops the start, not a reset
        except ConfigError as e:
            raise StartupError(str(e)) from None
        self.dt_ns = self.world.arm.dt_ns
        self.plant = self._new_plant()
        self._watchdog_ns = round(float(self.get_parameter("watchdog_timeout").value) * 1e9)

        self.hot_group = hot.HotCallbackGroup()
        own, pub = self._own, self.destroy_publisher
        rel = contract.relative
        self.js_pub = own(self.create_publisher(JointState, rel(contract.JOINT_STATES),
                                                qos.JOINT_STATES_QOS), pub)
        # A bare arm offers what ros2_control offers: /joint_states and the command topic.
        full = not self.bare
        self.clock_pub = own(self.create_publisher(ClockMsg, rel(contract.CLOCK), qos.CLOCK_QOS),
                             pub) if full else None
        self.diag_pub = own(self.create_publisher(DiagnosticArray, rel(contract.DIAGNOSTICS),
                                                  qos.DIAGNOSTICS_QOS), pub) if full else None
        self.marker_pub = own(self.create_publisher(MarkerArray, rel(contract.MARKERS),
                                                    qos.MARKERS_QOS), pub) if full else None
        self.description_pub = own(self.create_publisher(
            String, rel(contract.ROBOT_DESCRIPTION), qos.ROBOT_DESCRIPTION_QOS), pub) if full else None
        self._described: float | None = None    # the payload of the last /robot_description
        self.cmd_sub = own(self.create_subscription(
            Float64MultiArray, rel(contract.COMMANDS), lambda _m: None, qos.COMMANDS_QOS,
            callback_group=self.hot_group, raw=True), self.destroy_subscription)
        hot_subs = [self.cmd_sub]
        if self.mode == "lockstep" and not self.bare:    # a bare arm has no flow control
            self.recorded_sub = own(self.create_subscription(
                Header, rel(contract.RECORDED_THROUGH), lambda _m: None,
                qos.profile(contract.RECORDED_THROUGH), callback_group=self.hot_group, raw=True),
                self.destroy_subscription)
            hot_subs.append(self.recorded_sub)
        self.hot = hot.HotSubscriptions(self, hot_subs, self.hot_group)
        if full:
            own(self.create_service(Trigger, contract.private(contract.RESET_SERVICE),
                                    self._on_reset), self.destroy_service)
            steady = Clock(clock_type=ClockType.STEADY_TIME)
            own(self.create_timer(1.0, self._publish_status, clock=steady), self.destroy_timer)
            self.marker_timer = own(self.create_timer(
                float(self.get_parameter("marker_period").value), self._publish_markers,
                clock=steady), self.destroy_timer)
            # once discovery had time to find a graph already running here: refuse to join it
            self._alone_looks = 0
            self._alone_timer = own(self.create_timer(STARTUP_LOOK, self._refuse_if_not_alone,
                                                      clock=steady), self.destroy_timer)
            self._drivers = presence.AliveWriters(self, contract.ROBOT_DESCRIPTION, String)
            own(self._drivers.subscription, self.destroy_subscription)

        # Hot-loop state: written by the hot thread only (the executor reads some of it).
        self.sample = cdr.JointStateWriter(self.world.arm.joint_names)
        self.clock = cdr.ClockWriter()
        self.cmd = np.zeros(3)              # the last valid command, held
        self.cmd_time: int | None = None    # monotonic ns of its arrival; None: none since reset
        self.zero = np.zeros(3)
        self.epoch_ns = 0                   # stamp of sample 0 since the last reset
        self.stamp_ns = 0                   # stamp of the newest sample
        self.awaiting_first = False         # lockstep: no command since the reset yet
        self.last_publish = 0
        self.watchdog_tripped = False
        self.watchdog_trips = 0
        self.protective_stops = 0           # since the node started, as watchdog_trips
        self.resets = 0
        self.rejected = 0
        self.commands = 0
        self.late_ticks = 0
        self.overruns = 0
        self.step_times = np.zeros(STATS_SIZE, dtype=np.int64)
        # lockstep flow control (hot thread)
        self.flow = False                   # a recorder acknowledges this trial
        self.recorded_ns = 0                # the newest stamp it acknowledged
        self.held: bytes | None = None      # a command held until the recorder catches up
        self.held_since = 0
        self.recorder_waits = 0
        self.recorder_timeouts = 0
        self.n_steps = 0                    # steps since the node started (indexes step_times)
        self._stats_from = 0
        self._stats_time = time.monotonic_ns()
        self.requests = hot.HotRequests(self.hot)
        self._published = False             # any sample yet (sim time starts at 0)
        if full:
            self._markers = ArmMarkers(self.world)
            self._publish_markers()         # also compiles (or loads) the marker geometry now
        self._reset()
        self.configured = True

    def _activate(self) -> None:
        # Commands sent while inactive are not applied: drop them before the loop takes any.
        while self.hot.take(0) is not None:
            self.ignored += 1
        self.loop = hot.HotThread(
            "arm_simulator step loop",
            self._lockstep_loop if self.mode == "lockstep" else self._realtime_loop, self.hot,
            self.get_logger())
        # lockstep never raises the priority: it waits for each command, it keeps no deadline
        self.loop.start(int(self.get_parameter("rt_priority").value)
                        if self.mode == "realtime" else 0)
        self.active = True
        gc.freeze()     # what exists now lives as long as the node: no collector passes over it
        self.get_logger().info(
            f"{self.mode} driver{' (bare)' if self.bare else ''} active ({self.plant.physics} "
            f"physics): dt {self.dt_ns} ns, payload {self.plant.payload} kg, arena "
            f"{list(self.world.arena.names)}")

    def _deactivate(self) -> None:
        """Stop stepping and hold zero torque: the loop ends after its current step, and no
        command from before is applied when the node is activated again."""
        if not self.active:
            return
        self.active = False
        self.close()
        self.cmd[:] = 0.0
        self.cmd_time = None

    def _release(self) -> None:
        """Undo configure: every interface it made, the plant and the world."""
        self.configured = False
        for entity, destroy in reversed(getattr(self, "_entities", [])):
            destroy(entity)
        self._entities = []

    # --- parameters ---------------------------------------------------------------------
    def _declare_others(self, d: Defaults) -> None:
        self.declare_parameter(contract.NOISE_SEED, int(d[contract.NOISE_SEED]),
                               descriptors.int_descriptor(
                                   "seed of the sensor noise stream; next ~/reset",
                                   *DERIVED_SEED_RANGE))
        self.declare_parameter("rt_priority", int(d["rt_priority"]), descriptors.int_descriptor(
            "realtime mode: SCHED_FIFO priority of the step thread, as ros2_control's controller "
            "manager uses (0: normal scheduling; lockstep never raises it)", *PRIORITY_RANGE,
            read_only=True))
        self.declare_parameter(contract.MODE, str(d[contract.MODE]), descriptors.string_descriptor(
            "realtime: wall-clock 1 kHz; lockstep: one step per command", True, contract.MODES))
        self.declare_parameter("arm_file", str(d["arm_file"]), descriptors.string_descriptor(
            "arm and task parameter file (path, or name in the package's config folder)", True))
        self.declare_parameter("arena_file", str(d["arena_file"]), descriptors.string_descriptor(
            "arena parameter file (path, or name in the package's config folder)", True))
        self.declare_parameter(contract.AUTOSTART, bool(d[contract.AUTOSTART]),
                               descriptors.bool_descriptor(
            "configure and activate at start-up (false: wait for the lifecycle services)", True))
        self.declare_parameter(contract.BARE, bool(d[contract.BARE]), descriptors.bool_descriptor(
            "offer only /joint_states and /effort_controller/commands, like a ros2_control arm: "
            "no ~/reset, /diagnostics, /clock, markers or description, no contact test; "
            "payload_mass takes effect at once", True))

    def _new_plant(self) -> Plant:
        noise = SensorNoise(float(self.get_parameter(contract.NOISE_Q_STD).value),
                            float(self.get_parameter(contract.NOISE_QD_STD).value),
                            int(self.get_parameter(contract.NOISE_SEED).value))
        payload = float(self.get_parameter(contract.PAYLOAD_MASS).value)
        # a bare arm reports no events (the adapter judges them from the joint states)
        return self.plant_factory(self.world, payload, noise.validate(), events=not self.bare)

    def _on_set(self, params: list[Parameter]) -> SetParametersResult:
        for p in params:
            if p.name in FLOAT_PARAMS:
                lo, hi, _ = FLOAT_PARAMS[p.name]
                err = range_error(p.name, p.value, lo, hi)
                if err:
                    return descriptors.rejected(err)
            elif p.name == contract.NOISE_SEED:
                v = p.value
                lo_s, hi_s = DERIVED_SEED_RANGE
                if isinstance(v, bool) or not isinstance(v, int) or not lo_s <= v <= hi_s:
                    return descriptors.rejected(outside(contract.NOISE_SEED, repr(v), lo_s, hi_s))
        return descriptors.accepted()

    def _after_set(self, params: list[Parameter]) -> None:
        if not self.configured:
            return      # configure reads them
        for p in params:
            if self.bare and p.name == contract.PAYLOAD_MASS:
                # A bare arm has no reset: its payload changes when it is mounted, i.e. now
                # (the stand-in for an operator, docs/interfaces.md "A bare arm").
                self._set_payload(float(p.value))
            elif p.name == "watchdog_timeout":
                self._watchdog_ns = round(float(p.value) * 1e9)
            elif p.name == "marker_period" and not self.bare:
                self.marker_timer.timer_period_ns = round(float(p.value) * 1e9)

    def _set_payload(self, payload: float) -> None:
        def apply() -> None:
            self.plant.payload = payload
        if self.active:
            self.requests.call(apply)
        else:
            apply()

    # --- services -----------------------------------------------------------------------
    def _other_driver(self) -> str | None:
        """Another live driver in this domain and namespace, in one line. A node whose process
        was killed stays in the node list for the DDS participant lease (20 s) - a driver, or a
        learner, restarted after it must go on - so only a driver whose /robot_description
        writer is alive counts (this one's own counts as one); the learner checks the rest."""
        other = presence.clash(self, (contract.DRIVER_NODE,), (contract.JOINT_STATES,))
        return other if other is not None and self._drivers.count > 1 else None

    def _refuse_if_not_alone(self) -> None:
        # Discovery on a loaded machine can take longer than one look: look again every
        # STARTUP_LOOK s for STARTUP_LOOKS looks, then stop looking (resets still check).
        self._alone_looks += 1
        if self._alone_looks >= STARTUP_LOOKS:
            self._alone_timer.cancel()
        # another live driver here: this one does not start (the running one refuses resets
        # while both are up)
        other = self._other_driver()
        if other is not None:
            self.get_logger().error(f"not starting: {other}")
            self.loop.exit_code = runner.EXIT_NOT_ALONE
            os.kill(os.getpid(), signal.SIGTERM)

    def _on_reset(self, _req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        if not self.active:
            res.success = False
            res.message = "reset failed: the driver is inactive (activate it through ~/change_state)"
            return res
        other = self._other_driver()
        if other is not None:       # two drivers mixed: a trial here would be neither one's
            res.success = False
            res.message = f"reset refused: {other}"
            return res
        try:
            t0 = self.requests.call(self._reset)
        except (TimeoutError, ValueError) as e:
            res.success = False
            res.message = f"reset failed: {e}"
            return res
        res.success = True
        res.message = contract.reset_answer(t0)
        return res

    # --- the hot loop -------------------------------------------------------------------
    def _reset(self) -> int:
        """Arm at the start at rest, protective stop cleared, command zeroed, the payload and
        noise parameters applied; publishes sample 0 and returns its stamp. Sim time goes on
        across resets (sample 0 is one dt after the newest sample), so /clock never jumps back."""
        self.plant = self._new_plant()
        if self.plant.payload != self._described and not self.bare:
            self._describe()
        # Commands taken up to now answered samples of the previous trial.
        while self.hot.take(0) is not None:
            pass
        self.cmd[:] = 0.0
        self.cmd_time = None
        self.watchdog_tripped = False
        self.epoch_ns = self.stamp_ns + self.dt_ns if self._published else 0
        self._published = True
        self.awaiting_first = self.mode == "lockstep"
        if self.mode == "lockstep":
            self.held = None
            self.recorded_ns = self.epoch_ns
            self.flow = not self.bare and self.recorded_sub.get_publisher_count() > 0
        self._write_sample()
        self._publish_sample()
        self.resets += 1
        self._event(contract.RESET_STATUS, DiagnosticStatus.OK, "reset",
                    {"t0_ns": self.epoch_ns, "resets": self.resets})
        return self.epoch_ns

    def _describe(self) -> None:
        """``/robot_description`` of the arm holding the payload now applied: generated from the
        World this driver simulates, so the description and the simulator cannot disagree."""
        self._described = self.plant.payload
        assert self.description_pub is not None
        self.description_pub.publish(String(data=robot_description(self.world, self.plant.payload)))

    def _write_sample(self) -> None:
        q, qd = self.plant.measured()
        s = self.sample
        s.position[:] = q
        s.velocity[:] = qd
        s.effort[:] = self.plant.applied
        self.stamp_ns = self.epoch_ns + self.plant.k * self.dt_ns
        s.set_stamp(self.stamp_ns)

    def _publish_sample(self) -> None:
        self.js_pub.publish(self.sample.serialized())
        if self.clock_pub is not None:
            self.clock_pub.publish(self.clock.serialized(self.stamp_ns))
        self.last_publish = time.monotonic_ns()

    def _step(self, tau: np.ndarray) -> None:
        event = self.plant.apply(tau)
        self._write_sample()
        if event is not None:
            # Before the sample it refers to, so that a live judge has it in time.
            self.protective_stops += 1
            self._event(contract.PROTECTIVE_STOP_STATUS, DiagnosticStatus.ERROR,
                        f"protective stop: {event}",
                        {**contract.event_values(event, self.stamp_ns),
                         "protective_stops": self.protective_stops})
            self.get_logger().warn(f"protective stop: {event} at stamp {self.stamp_ns} "
                                   f"(latched until ~/reset)")
        self._publish_sample()
        self.step_times[self.n_steps % STATS_SIZE] = self.last_publish
        self.n_steps += 1

    def _take_command(self, b: bytes) -> bool:
        """Validate a serialized command; a valid one becomes the held command."""
        try:
            data = cdr.read_command(b)
        except errors.CdrError as e:
            return self._reject(f"undecodable command ({e})")
        if data.shape[0] != 3:
            return self._reject(f"command has {data.shape[0]} values, expected 3 (joint order "
                                f"{', '.join(self.world.arm.joint_names)})")
        if not (math.isfinite(data[0]) and math.isfinite(data[1]) and math.isfinite(data[2])):
            return self._reject(f"command has a non-finite value: {list(data)}")
        self.cmd[:] = data
        self.cmd_time = time.monotonic_ns()
        self.commands += 1
        return True

    def _reject(self, why: str) -> bool:
        self.rejected += 1
        self.get_logger().warn(f"rejected command: {why}; keeping the last valid command",
                               throttle_duration_sec=1.0)
        return False

    def _lockstep_loop(self) -> None:
        hot, stop = self.hot, self.loop.stop
        while not stop.is_set():
            hot.wait(BARE_REPUBLISH_NS if self.bare else
                     REPUBLISH_NS if self.awaiting_first else 200_000_000)
            self.requests.run_pending()
            while not self.bare and (a := hot.take(1)) is not None:
                try:
                    through = cdr.read_header_stamp(a)
                except errors.CdrError:
                    continue        # not an acknowledgement: the timeout still bounds the wait
                if through > self.recorded_ns:
                    self.recorded_ns = through
                    self.held_since = time.monotonic_ns()   # the recorder is alive
            while (b := self.held if self.held is not None else hot.take(0)) is not None:
                if self.flow and self._ahead_of_recorder():
                    self.held = b       # the wait set wakes on the recorder's next message
                    break
                self.held = None
                # Every command answers the newest sample, valid or not: a rejected one holds
                # the last valid command for this step.
                self._take_command(b)
                self.awaiting_first = False
                self._step(self.cmd)
            # bare: the newest sample again while nobody answers it (it has no reset to say t0)
            if ((self.bare and time.monotonic_ns() - self.last_publish >= BARE_REPUBLISH_NS)
                    or (self.awaiting_first
                        and time.monotonic_ns() - self.last_publish >= REPUBLISH_NS)):
                self._publish_sample()

    def _ahead_of_recorder(self) -> bool:
        """Whether the next sample would be more than FLOW_WINDOW steps ahead of what the recorder
        took; a recorder that acknowledged nothing new for RECORDER_TIMEOUT_NS while a command was
        held is given up on for this trial."""
        ahead = self.plant.k + 1 - (self.recorded_ns - self.epoch_ns) // self.dt_ns
        if ahead <= contract.FLOW_WINDOW:
            return False
        now = time.monotonic_ns()
        if self.held is None:
            self.held_since = now
            self.recorder_waits += 1
            return True
        if now - self.held_since < RECORDER_TIMEOUT_NS:
            return True
        self.flow = False
        self.recorder_timeouts += 1
        self.get_logger().warn(f"lockstep: the learner's recorder acknowledged nothing for "
                               f"{RECORDER_TIMEOUT_NS * 1e-9:g} s; not waiting for it this trial")
        return False

    def _realtime_loop(self) -> None:
        hot, stop, dt = self.hot, self.loop.stop, self.dt_ns
        deadline = time.monotonic_ns() + dt
        while not stop.is_set():
            now = time.monotonic_ns()
            if now < deadline:
                hot.wait(deadline - now)
                self.requests.run_pending()
                while (b := hot.take(0)) is not None:
                    self._take_command(b)
                continue
            self.requests.run_pending()     # also while catching up
            while (b := hot.take(0)) is not None:
                self._take_command(b)
            if self.cmd_time is not None and now - self.cmd_time > self._watchdog_ns:
                tau = self.zero
                if not self.watchdog_tripped:
                    self.watchdog_tripped = True
                    self.watchdog_trips += 1
                    self._event(contract.WATCHDOG_STATUS, DiagnosticStatus.WARN,
                                f"watchdog: no command for {self._watchdog_ns * 1e-9:g} s, "
                                f"torque zeroed", {"watchdog_trips": self.watchdog_trips,
                                                   "stamp_ns": self.stamp_ns + dt})
            else:
                tau = self.cmd
                self.watchdog_tripped = False
            self._step(tau)
            if now - deadline > dt:
                self.late_ticks += 1
            deadline += dt
            if time.monotonic_ns() - deadline > MAX_LAG_NS:
                self.overruns += 1
                deadline = time.monotonic_ns() + dt

    # --- diagnostics and markers (executor thread) --------------------------------------
    def _status(self, name: str, level: int, message: str,
                values: dict[str, Any]) -> DiagnosticStatus:
        return DiagnosticStatus(level=level, name=name, message=message,
                                hardware_id=contract.DRIVER_NODE, values=_kv(values))

    def _event(self, name: str, level: int, message: str, values: dict[str, Any]) -> None:
        """A part's status at once, when it changes (``name``: one of contract.DRIVER_STATUSES)."""
        if self.diag_pub is None:
            return      # bare: no /diagnostics
        msg = DiagnosticArray()
        msg.header.stamp = time_msg(self.stamp_ns)
        msg.status = [self._status(name, level, message, values)]
        self.diag_pub.publish(msg)

    def _period_stats(self) -> tuple[float, float, float]:
        """(achieved rate Hz, mean period ms, p99 period ms) of the steps since the last call."""
        n, now = self.n_steps, time.monotonic_ns()
        first = max(self._stats_from, n - STATS_WINDOW)
        elapsed = (now - self._stats_time) * 1e-9
        rate = (n - self._stats_from) / elapsed if elapsed > 0 else 0.0
        self._stats_from, self._stats_time = n, now
        if n - first < 3:
            return rate, math.nan, math.nan
        idx = np.arange(first, n) % STATS_SIZE
        periods = np.diff(self.step_times[idx]) * 1e-6
        return rate, float(periods.mean()), float(np.percentile(periods, 99))

    def _publish_status(self) -> None:
        rate, mean, p99 = self._period_stats()
        plant = self.plant
        level = DiagnosticStatus.ERROR if plant.stop_event else (
            DiagnosticStatus.WARN if self.watchdog_tripped else DiagnosticStatus.OK)
        message = ("inactive" if not self.active else
                   f"protective stop: {plant.stop_event}" if plant.stop_event else
                   "watchdog: torque zeroed" if self.watchdog_tripped else
                   "waiting for the first command" if self.awaiting_first else "running")
        values = {
            "mode": self.mode, "physics": plant.physics, "achieved_rate_hz": rate,
            "period_mean_ms": mean,
            "period_p99_ms": p99, "real_time_factor": rate * self.dt_ns * 1e-9,
            "watchdog_trips": self.watchdog_trips, "watchdog_active": self.watchdog_tripped,
            "watchdog_timeout_s": self._watchdog_ns * 1e-9,
            "rejected_commands": self.rejected, "commands": self.commands,
            "protective_stop": plant.stop_event or "", "steps": plant.k,
            "t0_ns": self.epoch_ns, "stamp_ns": self.stamp_ns, contract.PAYLOAD_MASS: plant.payload,
            "late_ticks": self.late_ticks, "overruns": self.overruns,
            "rt_priority": self.loop.rt_priority if self.active else 0,
            "ignored_commands": self.ignored,
            "command_publishers": self.cmd_sub.get_publisher_count(),
            "recorder_waits": self.recorder_waits, "recorder_timeouts": self.recorder_timeouts,
        }
        stop = plant.stop_event
        realtime = self.mode == "realtime"
        msg = DiagnosticArray()
        msg.header.stamp = time_msg(self.stamp_ns)
        msg.status = [
            self._status(contract.DRIVER_STATUS, level, message, values),
            # no "event" key here: a judge reads each event once, from the status sent with it
            self._status(contract.PROTECTIVE_STOP_STATUS,
                         DiagnosticStatus.ERROR if stop else DiagnosticStatus.OK,
                         f"protective stop: {stop}" if stop else "clear",
                         {"protective_stop": stop or "", "protective_stops": self.protective_stops}),
            self._status(contract.WATCHDOG_STATUS,
                         DiagnosticStatus.WARN if self.watchdog_tripped else DiagnosticStatus.OK,
                         "torque zeroed" if self.watchdog_tripped else
                         "commands fresh" if realtime else "none in lockstep",
                         {"watchdog_active": self.watchdog_tripped,
                          "watchdog_trips": self.watchdog_trips,
                          "watchdog_timeout_s": self._watchdog_ns * 1e-9}),
            self._status(contract.RESET_STATUS, DiagnosticStatus.OK,
                         f"{self.resets} resets", {"resets": self.resets, "t0_ns": self.epoch_ns}),
        ]
        assert self.diag_pub is not None
        self.diag_pub.publish(msg)

    def _publish_markers(self) -> None:
        plant = self.plant
        assert self.marker_pub is not None
        self.marker_pub.publish(self._markers.message(plant.q.copy(), plant.payload, self.stamp_ns))

    # --- shutdown -----------------------------------------------------------------------


def main(args: list[str] | None = None) -> int:
    return runner.run_hot_node(ArmSimulator, args)


if __name__ == "__main__":
    sys.exit(main())
