"""The arm driver without ROS (docs/interfaces.md): one plant stepped in lockstep or in realtime,
with the rules every driver node of this package keeps - command validation, the held command,
the plant's saturation and protective stop, the watchdog, the flow-control window, reset - and
the counters and status values. The node (nodes/simulator.py) feeds it the serialized messages
its hot thread takes and publishes what it is told to; all time comes from ``clock`` (monotonic
ns), so a test drives it with ticks of its own.

- lockstep: :meth:`lockstep_wake` after each wake of the hot thread: the recorder's
  acknowledgements, then one step per command, a command that would put the next sample more
  than ``contract.FLOW_WINDOW`` steps ahead of the recorder held (at most
  ``RECORDER_TIMEOUT_NS``); sample 0 again every ``REPUBLISH_NS`` until the first command (a bare
  arm: its newest sample every ``BARE_REPUBLISH_NS``).
- realtime: :meth:`until_deadline`, then either wait and :meth:`take_commands`, or
  :meth:`tick`: one step at each absolute deadline, late ticks caught up and counted, re-anchored
  past ``MAX_LAG_NS``; a command older than ``watchdog_ns`` is replaced by zero torque.

The step itself allocates nothing the plant does not, and builds no dict.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from weightlift_ros.driver import status
from weightlift_ros.driver.status import ERROR, OK, WARN, Status
from weightlift_ros.engine.trial import PlantFactory
from weightlift_ros.model.world import World
from weightlift_ros.rosio import cdr, contract, errors
from weightlift_ros.sim.noise import SensorNoise
from weightlift_ros.sim.plant import Plant

REPUBLISH_NS = 5_000_000          # lockstep: sample 0 again every 5 ms until the first command
# a bare arm in lockstep: its newest sample again every 50 ms while nobody answers it. Slower than
# REPUBLISH_NS because a reader that is not the answerer (the adapter while the controller
# drives) queues every copy: at 200 Hz a rclpy executor's per-callback cost let 1000 copies pile
# up ahead of each new sample (5 s a step, measured); at 20 Hz they cost nothing.
BARE_REPUBLISH_NS = 50_000_000
IDLE_WAIT_NS = 200_000_000        # lockstep: a wait with nothing due (a reset request wakes it)
# lockstep: a recorder that acknowledged nothing for this long is given up on for the trial (a
# learner killed mid-trial must not stop the graph); the trial then shows its losses and is retried
RECORDER_TIMEOUT_NS = 5_000_000_000
# realtime: a late loop catches up (the arm moved on under the held command meanwhile, as a real
# arm would), unless it fell this far behind (a suspended process): then it re-anchors.
MAX_LAG_NS = 1_000_000_000
STATS_SIZE = 32768                # step times kept for the rate and jitter figures
STATS_WINDOW = 16384              # at most this many are read, so the writer never laps the reader

Warn = Callable[[str, bool], None]         # (text, throttled): a rejected command is throttled


class Source(Protocol):
    """Where the serialized messages come from (nodes/hot.py's HotSubscriptions): subscription
    0 the commands, 1 the recorder's acknowledgements; None when none is waiting."""

    def take(self, i: int) -> bytes | None: ...


class DriverCore:
    """``source``: the messages taken (:class:`Source`); ``publish()``: send :attr:`sample` (and the clock at
    :attr:`stamp_ns`); ``report(status)``: send an event status at once; ``warn``: log;
    ``recorder_present()``: whether a recorder acknowledges (read at each reset). A bare arm
    (``bare``) has no flow control, reports no events and re-publishes its newest sample."""

    def __init__(self, world: World, mode: str, source: Source, publish: Callable[[], None],
                 report: Callable[[Status], None], warn: Warn, *,
                 plant_factory: PlantFactory = Plant, bare: bool = False,
                 watchdog_ns: int = 100_000_000,
                 recorder_present: Callable[[], bool] = lambda: False,
                 clock: Callable[[], int] = time.monotonic_ns) -> None:
        if mode not in contract.MODES:
            raise ValueError(f"mode: expected one of {', '.join(contract.MODES)}, got {mode!r}")
        self.world, self.mode, self.bare = world, mode, bare
        self.lockstep = mode == "lockstep"
        self.dt_ns = world.arm.dt_ns
        self.watchdog_ns = watchdog_ns
        self.plant_factory = plant_factory
        self._source, self._publish, self._report, self._warn = source, publish, report, warn
        self._recorder_present = recorder_present
        self.clock = clock
        self.plant: Plant = plant_factory(world, 0.0, None, events=not bare)
        self.sample = cdr.JointStateWriter(world.arm.joint_names)
        self.cmd = np.zeros(3)              # the last valid command, held
        self.cmd_time: int | None = None    # clock ns of its arrival; None: none since reset
        self.zero = np.zeros(3)
        self.active = False
        self.epoch_ns = 0                   # stamp of sample 0 since the last reset
        self.stamp_ns = 0                   # stamp of the newest sample
        self.awaiting_first = False         # lockstep: no command since the reset yet
        self.last_publish = 0
        self.watchdog_tripped = False
        self.watchdog_trips = 0
        self.protective_stops = 0           # since the core was made, as watchdog_trips
        self.resets = 0
        self.rejected = 0
        self.commands = 0
        self.ignored = 0                    # commands that arrived while inactive, discarded
        self.late_ticks = 0
        self.overruns = 0
        self.step_times = np.zeros(STATS_SIZE, dtype=np.int64)
        self.n_steps = 0                    # steps since the core was made (indexes step_times)
        self._stats_from = 0
        self._stats_time = clock()
        # lockstep flow control
        self.flow = False                   # a recorder acknowledges this trial
        self.recorded_ns = 0                # the newest stamp it acknowledged
        self.held: bytes | None = None      # a command held until the recorder catches up
        self.held_since = 0
        self.recorder_waits = 0
        self.recorder_timeouts = 0
        self.deadline = 0                   # realtime: clock ns of the next step
        self._now = 0
        self._published = False             # any sample yet (sim time starts at 0)

    # --- lifecycle and reset -------------------------------------------------------------
    def activate(self) -> None:
        """Commands sent while inactive are not applied: dropped (counted) before any is taken."""
        while self._source.take(0) is not None:
            self.ignored += 1
        self.active = True

    def start_ticks(self) -> None:
        """Realtime: the first step one dt from now (the step thread calls it as it starts)."""
        self.deadline = self.clock() + self.dt_ns

    def deactivate(self) -> None:
        """Hold zero torque: no command from before applies when activated again."""
        self.active = False
        self.cmd[:] = 0.0
        self.cmd_time = None

    def reset(self, payload: float, noise: SensorNoise | None) -> int:
        """Arm at the start at rest, protective stop cleared, command zeroed, ``payload`` and
        ``noise`` applied; publishes sample 0 and returns its stamp. Sim time goes on across
        resets (sample 0 is one dt after the newest sample), so the clock never jumps back."""
        self.plant = self.plant_factory(self.world, payload, noise, events=not self.bare)
        # Commands taken up to now answered samples of the previous trial.
        while self._source.take(0) is not None:
            pass
        self.cmd[:] = 0.0
        self.cmd_time = None
        self.watchdog_tripped = False
        self.epoch_ns = self.stamp_ns + self.dt_ns if self._published else 0
        self._published = True
        self.awaiting_first = self.lockstep
        if self.lockstep:
            self.held = None
            self.recorded_ns = self.epoch_ns
            self.flow = not self.bare and self._recorder_present()
        self._write_sample()
        self._send()
        self.resets += 1
        self._report(status.reset_event(self.epoch_ns, self.resets))
        return self.epoch_ns

    def mount(self, payload: float) -> None:
        """A bare arm's payload, mounted now: held from the next step on, the arm where it is (it
        has no reset; docs/interfaces.md, "A bare arm")."""
        self.plant.mount(payload)

    # --- one step ------------------------------------------------------------------------
    def _write_sample(self) -> None:
        q, qd = self.plant.measured()
        s = self.sample
        s.position[:] = q
        s.velocity[:] = qd
        s.effort[:] = self.plant.applied
        self.stamp_ns = self.epoch_ns + self.plant.k * self.dt_ns
        s.set_stamp(self.stamp_ns)

    def _send(self) -> None:
        self._publish()
        self.last_publish = self.clock()

    def step(self, tau: np.ndarray) -> None:
        event = self.plant.apply(tau)
        self._write_sample()
        if event is not None:
            # Before the sample it refers to, so that a live judge has it in time.
            self.protective_stops += 1
            self._report(status.protective_stop_event(event, self.stamp_ns, self.protective_stops))
            self._warn(f"protective stop: {event} at stamp {self.stamp_ns} (latched until "
                       f"~/reset)", False)
        self._send()
        self.step_times[self.n_steps % STATS_SIZE] = self.last_publish
        self.n_steps += 1

    def take_command(self, b: bytes) -> bool:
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
        self.cmd_time = self.clock()
        self.commands += 1
        return True

    def _reject(self, why: str) -> bool:
        self.rejected += 1
        self._warn(f"rejected command: {why}; keeping the last valid command", True)
        return False

    # --- lockstep ------------------------------------------------------------------------
    @property
    def wait_ns(self) -> int:
        """Lockstep: how long the hot thread may wait for a message before the next wake."""
        return (BARE_REPUBLISH_NS if self.bare else
                REPUBLISH_NS if self.awaiting_first else IDLE_WAIT_NS)

    def acknowledge(self, b: bytes) -> None:
        """A recorder's acknowledgement (a Header stamped with the newest sample it took)."""
        try:
            through = cdr.read_header_stamp(b)
        except errors.CdrError:
            return          # not an acknowledgement: the timeout still bounds the wait
        if through > self.recorded_ns:
            self.recorded_ns = through
            self.held_since = self.clock()      # the recorder is alive

    def lockstep_wake(self) -> None:
        source = self._source
        while not self.bare and (a := source.take(1)) is not None:
            self.acknowledge(a)
        while (b := self.held if self.held is not None else source.take(0)) is not None:
            if self.flow and self._ahead_of_recorder():
                self.held = b       # the wait set wakes on the recorder's next message
                break
            self.held = None
            # Every command answers the newest sample, valid or not: a rejected one holds the
            # last valid command for this step.
            self.take_command(b)
            self.awaiting_first = False
            self.step(self.cmd)
        # bare: the newest sample again while nobody answers it (it has no reset to say t0)
        if self.bare or self.awaiting_first:
            if self.clock() - self.last_publish >= (BARE_REPUBLISH_NS if self.bare
                                                    else REPUBLISH_NS):
                self._send()

    def _ahead_of_recorder(self) -> bool:
        """Whether the next sample would be more than FLOW_WINDOW steps ahead of what the recorder
        took; a recorder that acknowledged nothing new for RECORDER_TIMEOUT_NS while a command was
        held is given up on for this trial."""
        ahead = self.plant.k + 1 - (self.recorded_ns - self.epoch_ns) // self.dt_ns
        if ahead <= contract.FLOW_WINDOW:
            return False
        now = self.clock()
        if self.held is None:
            self.held_since = now
            self.recorder_waits += 1
            return True
        if now - self.held_since < RECORDER_TIMEOUT_NS:
            return True
        self.flow = False
        self.recorder_timeouts += 1
        self._warn(f"lockstep: the learner's recorder acknowledged nothing for "
                   f"{RECORDER_TIMEOUT_NS * 1e-9:g} s; not waiting for it this trial", False)
        return False

    # --- realtime ------------------------------------------------------------------------
    def until_deadline(self) -> int:
        """Realtime: ns until the next step is due (<= 0: due; then :meth:`tick`)."""
        self._now = now = self.clock()
        return self.deadline - now

    def take_commands(self) -> None:
        while (b := self._source.take(0)) is not None:
            self.take_command(b)

    def tick(self) -> None:
        """Realtime: the step due at the deadline :meth:`until_deadline` found passed."""
        self.take_commands()
        now, dt = self._now, self.dt_ns
        if self.cmd_time is not None and now - self.cmd_time > self.watchdog_ns:
            tau = self.zero
            if not self.watchdog_tripped:
                self.watchdog_tripped = True
                self.watchdog_trips += 1
                self._report(status.watchdog_event(self.watchdog_ns, self.watchdog_trips,
                                                   self.stamp_ns + dt))
        else:
            tau = self.cmd
            self.watchdog_tripped = False
        self.step(tau)
        if now - self.deadline > dt:
            self.late_ticks += 1
        self.deadline += dt
        if self.clock() - self.deadline > MAX_LAG_NS:
            self.overruns += 1
            self.deadline = self.clock() + dt

    # --- status --------------------------------------------------------------------------
    def period_stats(self) -> tuple[float, float, float]:
        """(achieved rate Hz, mean period ms, p99 period ms) of the steps since the last call."""
        n, now = self.n_steps, self.clock()
        first = max(self._stats_from, n - STATS_WINDOW)
        elapsed = (now - self._stats_time) * 1e-9
        rate = (n - self._stats_from) / elapsed if elapsed > 0 else 0.0
        self._stats_from, self._stats_time = n, now
        if n - first < 3:
            return rate, math.nan, math.nan
        idx = np.arange(first, n) % STATS_SIZE
        periods = np.diff(self.step_times[idx]) * 1e-6
        return rate, float(periods.mean()), float(np.percentile(periods, 99))

    def statuses(self, rt_priority: int = 0, command_publishers: int = 0) -> list[Status]:
        """The four named statuses sent once a second (contract.DRIVER_STATUSES, in that order);
        the node adds what only it knows (the step thread's priority, the command publishers)."""
        rate, mean, p99 = self.period_stats()
        plant = self.plant
        stop = plant.stop_event
        level = ERROR if stop else (WARN if self.watchdog_tripped else OK)
        message = ("inactive" if not self.active else
                   f"protective stop: {stop}" if stop else
                   "watchdog: torque zeroed" if self.watchdog_tripped else
                   "waiting for the first command" if self.awaiting_first else "running")
        values: dict[str, Any] = {
            "mode": self.mode, "physics": plant.physics, "achieved_rate_hz": rate,
            "period_mean_ms": mean,
            "period_p99_ms": p99, "real_time_factor": rate * self.dt_ns * 1e-9,
            "watchdog_trips": self.watchdog_trips, "watchdog_active": self.watchdog_tripped,
            "watchdog_timeout_s": self.watchdog_ns * 1e-9,
            "rejected_commands": self.rejected, "commands": self.commands,
            "protective_stop": stop or "", "steps": plant.k,
            "t0_ns": self.epoch_ns, "stamp_ns": self.stamp_ns, contract.PAYLOAD_MASS: plant.payload,
            "late_ticks": self.late_ticks, "overruns": self.overruns,
            "rt_priority": rt_priority if self.active else 0,
            "ignored_commands": self.ignored,
            "command_publishers": command_publishers,
            "recorder_waits": self.recorder_waits, "recorder_timeouts": self.recorder_timeouts,
        }
        return [
            Status(contract.DRIVER_STATUS, level, message, values),
            # no "event" key here: a judge reads each event once, from the status sent with it
            Status(contract.PROTECTIVE_STOP_STATUS, ERROR if stop else OK,
                   f"protective stop: {stop}" if stop else "clear",
                   {"protective_stop": stop or "", "protective_stops": self.protective_stops}),
            Status(contract.WATCHDOG_STATUS, WARN if self.watchdog_tripped else OK,
                   "torque zeroed" if self.watchdog_tripped else
                   "commands fresh" if not self.lockstep else "none in lockstep",
                   {"watchdog_active": self.watchdog_tripped,
                    "watchdog_trips": self.watchdog_trips,
                    "watchdog_timeout_s": self.watchdog_ns * 1e-9}),
            Status(contract.RESET_STATUS, OK, f"{self.resets} resets",
                   {"resets": self.resets, "t0_ns": self.epoch_ns}),
        ]
