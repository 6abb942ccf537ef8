"""The arm driver (node ``arm_simulator``, docs/interfaces.md): a thin ROS shell over
:class:`weightlift_ros.driver.core.DriverCore`, which steps the plant (the object the in-process
trial steps too) and keeps every rule of the driver - lockstep and its flow control, realtime and
its watchdog, command validation, the protective stop, reset, the counters and status values.

This node holds the parameters, the interfaces and the lifecycle. One thread of its own (the hot
loop) owns the core: it waits on the command subscription (and, in lockstep, the recorder's
acknowledgements), hands the core what it takes and publishes ``/joint_states`` and ``/clock``
when the core says so. In lockstep, with ``WEIGHTLIFT_DDS_THREAD=1``, the DDS receive thread
steps the core as each command or acknowledgement arrives when it can (nodes/hot.py's
``HotThread``, nodes/receive.py), under the loop's lock; a command the flow window holds
waits in the core for the next acknowledgement or the loop's next wake, so that thread never
waits. ``/clock`` is written only while it has a reader (nodes/sim_clock.py). Services,
parameters, the 1 Hz status and the markers run on the executor; a reset is handed to the hot
loop, which performs it between steps.
"""

from __future__ import annotations

import gc
import os
import signal
import sys

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, Header, String
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from weightlift_ros.driver.core import DriverCore
from weightlift_ros.driver.status import Status
from weightlift_ros.engine.trial import PlantFactory
from weightlift_ros.model.errors import ConfigError
from weightlift_ros.nodes import diagnostics, driver_params, hot, presence, qos, runner
from weightlift_ros.nodes.defaults import graph_world
from weightlift_ros.nodes.errors import StartupError
from weightlift_ros.nodes.managed import ManagedHotNode
from weightlift_ros.nodes.markers import ArmMarkers
from weightlift_ros.nodes.sim_clock import SimClock
from weightlift_ros.rosio import contract
from weightlift_ros.rosio.urdf import robot_description
from weightlift_ros.run.exit_codes import ExitCode
from weightlift_ros.sim.noise import SensorNoise
from weightlift_ros.sim.plant import Plant


class ArmSimulator(ManagedHotNode):
    """A managed node (docs/interfaces.md, "Lifecycle"): configure loads the world and the plant
    and creates the interfaces, activate starts the step loop, deactivate stops it with the held
    command zeroed, cleanup releases what configure made. ``autostart`` runs configure and
    activate at construction, so ``ros2 run`` and ``weightlift graph`` need no lifecycle calls."""

    # The arm it drives: the core's Plant; nodes/mujoco_driver.py's subclass puts MuJoCo's here.
    plant_factory: PlantFactory = Plant

    def __init__(self) -> None:
        super().__init__(contract.DRIVER_NODE)
        driver_params.declare(self)
        self.add_on_set_parameters_callback(driver_params.check)
        self.add_post_set_parameters_callback(self._after_set)
        self.bare = bool(self.get_parameter(contract.BARE).value)
        self.active = False
        if bool(self.get_parameter(contract.AUTOSTART).value):
            self._autostart()

    def _configure(self) -> None:
        self.mode = str(self.get_parameter(contract.MODE).value)
        if self.mode not in contract.MODES:
            raise StartupError(f"mode: expected one of {', '.join(contract.MODES)}, got {self.mode!r}")
        try:
            self.world = graph_world(str(self.get_parameter("arm_file").value),
                                    str(self.get_parameter("arena_file").value))
            robot_description(self.world)    # an arm it cannot describe stops the start, not a reset
        except ConfigError as e:
            raise StartupError(str(e)) from None

        self.hot_group = hot.HotCallbackGroup()
        own, pub = self._own, self.destroy_publisher
        rel = contract.relative
        self.js_pub = own(self.create_publisher(JointState, rel(contract.JOINT_STATES),
                                                qos.JOINT_STATES_QOS), pub)
        # A bare arm offers what ros2_control offers: /joint_states and the command topic.
        full = not self.bare
        self.sim_clock = SimClock(self, self._wake_loop) if full else None
        if self.sim_clock is not None:
            own(self.sim_clock.pub, pub)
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
        flow = self.mode == "lockstep" and full     # a bare arm has no flow control
        if flow:
            self.recorded_sub = own(self.create_subscription(
                Header, rel(contract.RECORDED_THROUGH), lambda _m: None,
                qos.profile(contract.RECORDED_THROUGH), callback_group=self.hot_group, raw=True),
                self.destroy_subscription)
            hot_subs.append(self.recorded_sub)
        self.hot = hot.HotSubscriptions(self, hot_subs, self.hot_group,
                                        dds_thread=self.mode == "lockstep")
        # bare: its one service stands in for an operator's hands (nodes/stand_in.py)
        own(self.create_service(Trigger, contract.private(
            contract.RESET_SERVICE if full else contract.PLACE_AT_START_SERVICE), self._on_reset),
            self.destroy_service)
        if full:
            steady = Clock(clock_type=ClockType.STEADY_TIME)
            own(self.create_timer(1.0, self._publish_status, clock=steady), self.destroy_timer)
            self.marker_timer = own(self.create_timer(
                float(self.get_parameter("marker_period").value), self._publish_markers,
                clock=steady), self.destroy_timer)
            # once discovery had time to find a graph already running here: refuse to join it
            self._sole = own(presence.SoleDriver(self, self._not_alone, steady),
                             presence.SoleDriver.destroy)

        self.requests = hot.HotRequests(self.hot)
        before = getattr(self, "core", None)
        self.core = DriverCore(
            self.world, self.mode, self.hot, self._publish_sample, self._event, self._warn,
            plant_factory=self.plant_factory, bare=self.bare,
            watchdog_ns=round(float(self.get_parameter("watchdog_timeout").value) * 1e9),
            recorder_present=(lambda: self.recorded_sub.get_publisher_count() > 0) if flow
            else (lambda: False))
        if before is not None:      # counted over the node's life, across configures
            self.core.ignored = before.ignored
        if full:
            self._markers = ArmMarkers(self.world)
            self._publish_markers()         # also compiles (or loads) the marker geometry now
        self._reset()

    def _activate(self) -> None:
        self.core.activate()        # drops the commands sent while inactive
        self.loop = hot.HotThread(
            "arm_simulator step loop",
            self._lockstep_loop if self.mode == "lockstep" else self._realtime_loop, self.hot,
            self.get_logger(), serve=self.core.lockstep_wake if self.mode == "lockstep" else None)
        # lockstep never raises the priority: it waits for each command, it keeps no deadline
        self.loop.start(int(self.get_parameter("rt_priority").value)
                        if self.mode == "realtime" else 0)
        self.active = True
        gc.freeze()     # what exists now lives as long as the node: no collector passes over it
        plant = self.core.plant
        self.get_logger().info(
            f"{self.mode} driver{' (bare)' if self.bare else ''} active ({plant.physics} "
            f"physics): dt {self.world.arm.dt_ns} ns, payload {plant.payload} kg, arena "
            f"{list(self.world.arena.names)}")

    def _deactivate(self) -> None:
        """Stop stepping and hold zero torque: the loop ends after its current step, and no
        command from before is applied when the node is activated again."""
        if not self.active:
            return
        self.active = False
        self.close()
        self.core.deactivate()

    # --- parameters ---------------------------------------------------------------------
    def _after_set(self, params: list[Parameter]) -> None:
        if not self.configured:
            return      # configure reads them
        for p in params:
            if self.bare and p.name == contract.PAYLOAD_MASS:
                # A bare arm has no reset: its payload changes when it is mounted, i.e. now
                # (the stand-in for an operator, docs/interfaces.md "A bare arm").
                self._set_payload(float(p.value))
            elif p.name == "watchdog_timeout":
                self.core.watchdog_ns = round(float(p.value) * 1e9)
            elif p.name == "marker_period" and not self.bare:
                self.marker_timer.timer_period_ns = round(float(p.value) * 1e9)

    def _set_payload(self, payload: float) -> None:
        def apply() -> None:
            self.core.mount(payload)
        if self.active:
            self.requests.call(apply)
        else:
            apply()

    # --- services -----------------------------------------------------------------------
    def _not_alone(self, other: str) -> None:
        self.get_logger().error(f"not starting: {other}")
        self.loop.exit_code = ExitCode.NOT_ALONE
        os.kill(os.getpid(), signal.SIGTERM)

    def _on_reset(self, _req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        if not self.active:
            res.success = False
            res.message = "reset failed: the driver is inactive (activate it through ~/change_state)"
            return res
        other = None if self.bare else self._sole.other()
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

    def _reset(self) -> int:
        """The core's reset with the payload and noise parameters (docs/interfaces.md, ~/reset);
        a new payload is described first."""
        noise = SensorNoise(float(self.get_parameter(contract.NOISE_Q_STD).value),
                            float(self.get_parameter(contract.NOISE_QD_STD).value),
                            int(self.get_parameter(contract.NOISE_SEED).value)).validate()
        payload = float(self.get_parameter(contract.PAYLOAD_MASS).value)
        if payload != self._described and not self.bare:
            self._describe(payload)
        return self.core.reset(payload, noise)

    def _describe(self, payload: float) -> None:
        """``/robot_description`` of the arm holding the payload now applied: generated from the
        World this driver simulates, so the description and the simulator cannot disagree."""
        self._described = payload
        assert self.description_pub is not None
        self.description_pub.publish(String(data=robot_description(self.world, payload)))

    # --- the hot loop: what the core says to send ---------------------------------------
    def _publish_sample(self) -> None:
        self.js_pub.publish(self.core.sample.serialized())
        if self.sim_clock is not None:
            self.sim_clock.sample(self.core.stamp_ns)

    def _wake_loop(self) -> None:
        hot_subs = getattr(self, "hot", None)   # None while a configure is creating it
        if hot_subs is not None:
            hot_subs.wake()

    def _clock_now(self) -> None:
        if self.sim_clock is not None:
            self.sim_clock.idle(self.core.stamp_ns, self.core.last_publish)

    def _event(self, status: Status) -> None:
        """A part's status at once, when it changes (one of contract.DRIVER_STATUSES)."""
        if self.diag_pub is not None:       # bare: no /diagnostics
            self.diag_pub.publish(diagnostics.array(self.core.stamp_ns, [status]))

    def _warn(self, text: str, throttled: bool) -> None:
        if throttled:
            self.get_logger().warn(text, throttle_duration_sec=1.0)
        else:
            self.get_logger().warn(text)

    def _lockstep_loop(self) -> None:
        hot, stop, core, pending = self.hot, self.loop.stop, self.core, self.requests.run_pending
        lock, clock_now = self.loop.lock, self._clock_now
        while not stop.is_set():
            hot.wait(core.wait_ns)
            with lock:
                pending()
                clock_now()
                core.lockstep_wake()

    def _realtime_loop(self) -> None:
        hot, stop, core, pending = self.hot, self.loop.stop, self.core, self.requests.run_pending
        core.start_ticks()
        while not stop.is_set():
            wait = core.until_deadline()
            if wait > 0:
                hot.wait(wait)
                pending()
                self._clock_now()
                core.take_commands()
                continue
            pending()     # also while catching up
            core.tick()

    # --- diagnostics and markers (executor thread) --------------------------------------
    def _publish_status(self) -> None:
        statuses = self.core.statuses(self.loop.rt_priority if self.active else 0,
                                      self.cmd_sub.get_publisher_count())
        assert self.diag_pub is not None
        self.diag_pub.publish(diagnostics.array(self.core.stamp_ns, statuses))

    def _publish_markers(self) -> None:
        plant = self.core.plant
        assert self.marker_pub is not None
        self.marker_pub.publish(self._markers.message(plant.q.copy(), plant.payload,
                                                      self.core.stamp_ns))


def main(args: list[str] | None = None) -> int:
    return runner.run_hot_node(ArmSimulator, args)


if __name__ == "__main__":
    sys.exit(main())
