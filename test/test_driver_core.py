"""The driver's rules in-process (weightlift_ros/driver/core.py), on a clock of ticks: what the
simulator node does in lockstep and realtime, the bare arm, reset, the watchdog, the protective
stop, the flow-control window against the recorder and the counters and status values - the
rules the real-process tests and the fault runs used to be the only ones to reach. The messages
are the real CDR bytes the node takes and publishes; the plant is the real one (the core's, and
MuJoCo's)."""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from typing import Any

import numpy as np
import pytest

from weightlift_ros.driver import core as driver
from weightlift_ros.driver.core import DriverCore
from weightlift_ros.driver.status import ERROR, OK, WARN, Status
from weightlift_ros.engine.trial import PlantFactory
from weightlift_ros.model.world import World
from weightlift_ros.rosio import cdr, contract
from weightlift_ros.sim.noise import SensorNoise
from weightlift_ros.sim.plant import Plant

WORLD = World.load()
DT = WORLD.arm.dt_ns
MS = 1_000_000
START_NS = 7_000_000_000        # the clock's value when a core is made (any will do)


class Ticks:
    """The core's clock: monotonic ns that move only when the test says."""

    def __init__(self) -> None:
        self.now = START_NS

    def __call__(self) -> int:
        return self.now

    def advance(self, ns: int) -> None:
        self.now += ns


class Rig:
    """A core with the node's side played by queues and lists: ``send`` puts a serialized
    command where the hot thread would take it, ``ack`` a recorder's acknowledgement;
    ``samples`` (bytes), ``events`` and ``warnings`` are what the core had sent or logged, in
    order (``log`` interleaves the samples' stamps and the events' names)."""

    def __init__(self, mode: str = "lockstep", *, bare: bool = False, recorder: bool = False,
                 watchdog_ms: int = 50, plant_factory: PlantFactory = Plant) -> None:
        self.clock = Ticks()
        self.inbox: list[deque[bytes]] = [deque(), deque()]
        self.samples: list[bytes] = []
        self.events: list[Status] = []
        self.warnings: list[tuple[str, bool]] = []
        self.log: list[Any] = []
        self.recorder = recorder
        self.core = DriverCore(WORLD, mode, self, self._publish, self._report,
                               lambda text, throttled: self.warnings.append((text, throttled)),
                               plant_factory=plant_factory, bare=bare,
                               watchdog_ns=watchdog_ms * MS,
                               recorder_present=lambda: self.recorder, clock=self.clock)
        self.reader = cdr.JointStateReader(WORLD.arm.joint_names)
        self._command = cdr.CommandWriter()

    # the node's side
    def take(self, i: int) -> bytes | None:
        q = self.inbox[i]
        return q.popleft() if q else None

    def _publish(self) -> None:
        b = self.core.sample.serialized()
        self.samples.append(b)
        self.log.append(cdr.read_header_stamp(b))

    def _report(self, status: Status) -> None:
        self.events.append(status)
        self.log.append(status.name)

    # the test's side
    def send(self, command: Sequence[float] | bytes) -> None:
        if isinstance(command, bytes):
            self.inbox[0].append(command)
            return
        if len(command) == 3:
            self._command.data[:] = command
            self.inbox[0].append(self._command.serialized())
        else:
            w = cdr.CommandWriter(len(command))
            w.data[:] = command
            self.inbox[0].append(w.serialized())

    def ack(self, stamp_ns: int) -> None:
        h = cdr.JointStateWriter(())       # any message that starts with a Header will do
        h.set_stamp(stamp_ns)
        self.inbox[1].append(h.serialized())

    def step(self, command: Sequence[float] | bytes) -> tuple[int, np.ndarray, np.ndarray,
                                                                np.ndarray]:
        """Lockstep: one command, one wake of the hot thread; the newest sample."""
        self.send(command)
        self.core.lockstep_wake()
        return self.newest()

    def newest(self) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
        stamp = self.reader.read(self.samples[-1])
        return stamp, self.reader.q.copy(), self.reader.qd.copy(), self.reader.effort.copy()

    def efforts(self) -> np.ndarray:
        """The applied torque of every sample sent."""
        out = np.zeros((len(self.samples), 3))
        for i, b in enumerate(self.samples):
            self.reader.read(b)
            out[i] = self.reader.effort
        return out

    def stamps(self) -> list[int]:
        return [cdr.read_header_stamp(b) for b in self.samples]

    def ticks(self, n: int) -> None:
        """Realtime: ``n`` deadlines, one dt apart, each met on time."""
        for _ in range(n):
            wait = self.core.until_deadline()
            if wait > 0:
                self.clock.advance(wait)
                assert self.core.until_deadline() == 0
            self.core.tick()

    def catch_up(self) -> int:
        """Realtime: the ticks the loop runs now, as it would without waiting."""
        n = 0
        while self.core.until_deadline() <= 0:
            self.core.tick()
            n += 1
        return n

    def status(self) -> dict[str, Any]:
        """The periodic driver status's values, with its level and message."""
        s = self.core.statuses()[0]
        return {**s.values, "_level": s.level, "_message": s.message}


def started(mode: str = "lockstep", payload: float = 0.0, noise: SensorNoise | None = None,
            **kw: Any) -> Rig:
    rig = Rig(mode, **kw)
    rig.core.reset(payload, noise)
    rig.core.activate()
    rig.core.start_ticks()
    return rig


def reference(commands: np.ndarray, payload: float = 0.0, noise: SensorNoise | None = None,
              plant_factory: PlantFactory = Plant,
              events: bool = True) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """The samples of the plant stepped directly with ``commands``: (q, qd, applied) each."""
    plant = plant_factory(WORLD, payload, noise, events=events)
    out = [(*plant.measured(), plant.applied.copy())]
    for u in commands:
        plant.apply(np.asarray(u, dtype=np.float64))
        out.append((*plant.measured(), plant.applied.copy()))
    return out


def assert_samples_equal(rig: Rig, expect: list[tuple[np.ndarray, np.ndarray, np.ndarray]],
                         samples: list[bytes]) -> None:
    assert len(samples) == len(expect)
    for b, (q, qd, eff) in zip(samples, expect, strict=True):
        rig.reader.read(b)
        np.testing.assert_array_equal(rig.reader.q, q)
        np.testing.assert_array_equal(rig.reader.qd, qd)
        np.testing.assert_array_equal(rig.reader.effort, eff)


ELBOW_PUSH = [0.0, 50.0, 0.0]           # the elbow alone, into its limit


def steps_to_joint_limit() -> int:
    plant = Plant(WORLD, 0.0)
    for k in range(1, 5000):
        if plant.apply(np.array(ELBOW_PUSH)) is not None:
            assert plant.stop_event == "joint_limit"
            return k
    raise AssertionError("the push never reached the limit")


# --- lockstep --------------------------------------------------------------------------------
def test_lockstep_steps_once_per_command_bit_for_bit_the_plant() -> None:
    noise = SensorNoise(0.01, 0.02, 11)
    rig = started(payload=0.75, noise=noise)
    t0 = rig.core.epoch_ns
    assert t0 == 0 and rig.stamps() == [0]              # sample 0 at once, sim time from 0
    commands = np.random.default_rng(3).uniform(-60, 60, size=(150, 3))
    for u in commands:
        rig.step(list(u))
    assert rig.stamps() == [k * DT for k in range(151)]
    assert_samples_equal(rig, reference(commands, 0.75, noise), rig.samples)
    s = rig.status()
    assert (s["commands"], s["steps"], s["rejected_commands"]) == (150, 150, 0)
    assert s["_message"] == "running" and s["_level"] == OK


def test_bad_commands_are_rejected_counted_and_the_last_valid_one_held() -> None:
    rig = started()
    sequence: list[tuple[list[float] | bytes, list[float]]] = [
        ([1.0, 2.0, 3.0], [1.0, 2.0, 3.0]),
        ([math.nan, 0.0, 0.0], [1.0, 2.0, 3.0]),           # non-finite: rejected, held
        ([4.0, 5.0], [1.0, 2.0, 3.0]),                     # wrong length: rejected, held
        ([1.0, 2.0, 3.0, 4.0], [1.0, 2.0, 3.0]),
        ([math.inf, 0.0, 0.0], [1.0, 2.0, 3.0]),
        (b"\x00\x01\x00\x00\x07", [1.0, 2.0, 3.0]),        # undecodable bytes
        (b"\x00\x00\x00\x00" + bytes(40), [1.0, 2.0, 3.0]),  # big-endian CDR: refused
        ([100.0, -100.0, 0.5], [50.0, -50.0, 0.5]),        # saturated at the arm's 50 Nm
    ]
    for command, effort in sequence:
        stamp, _, _, applied = rig.step(command)
        np.testing.assert_array_equal(applied, effort, err_msg=str(command))
    # every command, valid or not, answered the newest sample: one step each
    assert stamp == len(sequence) * DT
    s = rig.status()
    assert (s["rejected_commands"], s["commands"], s["steps"]) == (6, 2, len(sequence))
    rejected = [t for t, throttled in rig.warnings if t.startswith("rejected command")]
    assert len(rejected) == 6 and all(th for t, th in rig.warnings if t in rejected)
    assert any("has 2 values, expected 3 (joint order shoulder, elbow, wrist)" in t
               for t in rejected)


def test_sample_0_is_republished_every_5_ms_until_the_first_command() -> None:
    rig = started()
    core = rig.core
    assert core.awaiting_first and core.wait_ns == driver.REPUBLISH_NS
    rig.clock.advance(driver.REPUBLISH_NS - 1)
    core.lockstep_wake()
    assert len(rig.samples) == 1                        # not yet 5 ms
    for _ in range(4):
        rig.clock.advance(driver.REPUBLISH_NS)
        core.lockstep_wake()
    assert len(rig.samples) == 5 and len(set(rig.samples)) == 1   # the same bytes again
    assert rig.status()["_message"] == "waiting for the first command"
    rig.step([1.0, 0.0, 0.0])
    assert not core.awaiting_first and core.wait_ns == driver.IDLE_WAIT_NS
    rig.clock.advance(10 * driver.REPUBLISH_NS)
    core.lockstep_wake()
    assert rig.stamps()[-2:] == [0, DT]                 # answered: no copy any more


def test_reset_continues_sim_time_drops_old_commands_and_clears_the_state() -> None:
    rig = started()
    core = rig.core
    for _ in range(10):
        rig.step([0.0, 50.0, 0.0])
    newest = rig.stamps()[-1]
    rig.send([5.0, 5.0, 5.0])                           # sent for the old trial, not yet taken
    rig.send([6.0, 6.0, 6.0])
    t0 = core.reset(0.5, SensorNoise(0.01, 0.0, 3))
    assert t0 == newest + DT == rig.stamps()[-1]        # sim time goes on, never back
    assert rig.events[-1] == Status(contract.RESET_STATUS, OK, "reset", {"t0_ns": t0, "resets": 2})
    assert rig.log[-2:] == [t0, contract.RESET_STATUS]  # sample 0 first, then the event
    assert core.plant.payload == 0.5 and core.plant.k == 0 and core.awaiting_first
    # the old trial's commands were dropped: nothing steps until a new one comes
    core.lockstep_wake()
    assert rig.stamps()[-1] == t0
    # the held command was zeroed: a rejected first command holds zero torque
    stamp, _, _, effort = rig.step([math.nan, 0.0, 0.0])
    assert stamp == t0 + DT
    np.testing.assert_array_equal(effort, [0.0, 0.0, 0.0])
    assert rig.status()[contract.PAYLOAD_MASS] == 0.5 and rig.status()["t0_ns"] == t0


def test_a_joint_limit_latches_a_protective_stop_until_reset() -> None:
    k = steps_to_joint_limit()
    rig = started()
    for _ in range(k + 50):
        rig.step(ELBOW_PUSH)
    [stop] = [e for e in rig.events if e.name == contract.PROTECTIVE_STOP_STATUS]
    assert stop == Status(contract.PROTECTIVE_STOP_STATUS, ERROR, "protective stop: joint_limit",
                          {**contract.event_values("joint_limit", k * DT), "protective_stops": 1})
    # the event goes out before the sample it refers to, so a live judge has it in time
    i = rig.log.index(contract.PROTECTIVE_STOP_STATUS)
    assert rig.log[i + 1] == k * DT
    # latched: the push keeps coming, the applied torque stays zero
    efforts = rig.efforts()
    assert np.all(efforts[1:k + 1] == ELBOW_PUSH) and np.all(efforts[k + 1:] == 0.0)
    assert any("latched until ~/reset" in t for t, _ in rig.warnings)
    s = rig.core.statuses()
    assert (s[0].level, s[0].message, s[0].values["protective_stop"]) == (
        ERROR, "protective stop: joint_limit", "joint_limit")
    assert (s[1].level, s[1].message) == (ERROR, "protective stop: joint_limit")
    assert s[1].values == {"protective_stop": "joint_limit", "protective_stops": 1}
    assert contract.EVENT not in s[1].values             # the periodic status carries no event
    # a reset clears it; a command applies again; the count goes on
    rig.core.reset(0.0, None)
    assert rig.step([0.0, 0.5, 0.0])[3].tolist() == [0.0, 0.5, 0.0]
    s = rig.core.statuses()
    assert (s[1].level, s[1].message, s[1].values["protective_stops"]) == (OK, "clear", 1)


def test_activate_drops_commands_sent_while_inactive_and_deactivate_zeroes_the_held_one() -> None:
    rig = Rig()
    core = rig.core
    t0 = core.reset(0.0, None)
    assert rig.status()["_message"] == "inactive"
    for _ in range(5):
        rig.send([50.0, 50.0, 50.0])
    core.activate()
    s = rig.status()
    assert (s["ignored_commands"], s["commands"], s["steps"]) == (5, 0, 0)
    core.lockstep_wake()
    assert rig.stamps()[-1] == t0                       # none of the five stepped
    stamp, _, _, effort = rig.step([1.0, 2.0, 3.0])
    assert stamp == t0 + DT and effort.tolist() == [1.0, 2.0, 3.0]
    core.deactivate()
    assert rig.status()["_message"] == "inactive"
    for _ in range(3):
        rig.send([-50.0, -50.0, -50.0])
    core.activate()
    assert rig.status()["ignored_commands"] == 8
    # a rejected command holds the held command: zero since the deactivation, not [1, 2, 3]
    stamp2, _, _, effort = rig.step([math.nan, 0.0, 0.0])
    assert stamp2 == stamp + DT and effort.tolist() == [0.0, 0.0, 0.0]


# --- lockstep flow control -------------------------------------------------------------------
def test_the_flow_window_holds_a_command_until_the_recorder_acknowledges() -> None:
    w = contract.FLOW_WINDOW
    rig = started(recorder=True)
    core = rig.core
    assert core.flow
    for _ in range(w):
        rig.step([0.1, 0.0, 0.0])
    assert core.plant.k == w and core.recorder_waits == 0
    rig.step([0.2, 0.0, 0.0])                           # sample w + 1: past the window
    assert core.plant.k == w and core.held is not None and core.recorder_waits == 1
    rig.clock.advance(driver.RECORDER_TIMEOUT_NS // 2)
    core.lockstep_wake()                                # still nothing acknowledged: held
    assert core.plant.k == w
    rig.ack(0)                                          # sample 0 recorded: not enough yet
    core.lockstep_wake()
    assert core.plant.k == w
    rig.ack(DT)                                         # sample 1: one more step may go
    core.lockstep_wake()
    assert core.plant.k == w + 1 and core.held is None
    assert rig.newest()[3].tolist() == [0.2, 0.0, 0.0]  # the held command, applied once
    rig.ack(5 * DT)
    rig.inbox[1].append(b"\x00\x01")                    # not an acknowledgement: ignored
    for _ in range(10):
        rig.step([0.3, 0.0, 0.0])
    assert core.plant.k == w + 5 and core.recorder_waits == 2
    assert core.recorder_timeouts == 0 and core.flow


def test_a_silent_recorder_is_given_up_on_after_the_timeout_and_reset_re_arms_the_flow() -> None:
    w = contract.FLOW_WINDOW
    rig = started(recorder=True)
    core = rig.core
    for _ in range(w + 1):
        rig.step([0.0, 0.0, 0.0])
    assert core.plant.k == w
    rig.clock.advance(driver.RECORDER_TIMEOUT_NS - 1)
    core.lockstep_wake()
    assert core.plant.k == w and core.recorder_timeouts == 0
    rig.clock.advance(1)
    core.lockstep_wake()                                # 5 s held with nothing new: go on
    assert core.plant.k == w + 1 and not core.flow and core.recorder_timeouts == 1
    assert any("not waiting for it this trial" in t for t, _ in rig.warnings)
    for _ in range(500):
        rig.step([0.0, 0.0, 0.0])
    assert core.plant.k == w + 501
    s = rig.status()
    assert (s["recorder_waits"], s["recorder_timeouts"]) == (1, 1)
    core.reset(0.0, None)                               # the next trial waits again
    assert core.flow and core.held is None and core.recorded_ns == core.epoch_ns
    rig.recorder = False                                # no recorder at the next reset: no flow
    core.reset(0.0, None)
    for _ in range(w + 10):
        rig.step([0.0, 0.0, 0.0])
    assert core.plant.k == w + 10


def test_a_reset_drops_a_command_held_for_the_recorder() -> None:
    rig = started(recorder=True)
    for _ in range(contract.FLOW_WINDOW + 1):
        rig.step([0.0, 1.0, 0.0])
    assert rig.core.held is not None
    t0 = rig.core.reset(0.0, None)
    rig.core.lockstep_wake()
    assert rig.stamps()[-1] == t0 and rig.core.plant.k == 0


# --- the bare arm ------------------------------------------------------------------------------
def test_the_bare_arm_republishes_its_newest_sample_has_no_flow_and_no_events() -> None:
    k = steps_to_joint_limit()
    rig = started(bare=True, recorder=True)
    core = rig.core
    assert not core.flow and core.wait_ns == driver.BARE_REPUBLISH_NS
    commands = np.array([ELBOW_PUSH] * (k + 300))
    for u in commands:
        rig.step(list(u))
    # no contact test, no protective stop: the push stays applied past the limit
    assert [e.name for e in rig.events] == [contract.RESET_STATUS]
    assert_samples_equal(rig, reference(commands, events=False), rig.samples)
    n = len(rig.samples)
    rig.clock.advance(driver.BARE_REPUBLISH_NS - 1)
    core.lockstep_wake()
    assert len(rig.samples) == n
    rig.clock.advance(1)
    core.lockstep_wake()
    assert len(rig.samples) == n + 1 and rig.samples[-1] == rig.samples[-2]
    rig.inbox[1].append(b"never read")                  # a bare arm takes no acknowledgement
    core.lockstep_wake()
    assert len(rig.inbox[1]) == 1
    # its payload changes when mounted (the node sets it at once): the next step carries it
    core.mount(1.0)
    rig.step([0.0, 0.0, 0.0])
    assert rig.status()[contract.PAYLOAD_MASS] == 1.0


@pytest.mark.parametrize("physics", ["core", "mujoco"])
def test_a_payload_mounted_on_the_bare_arm_moves_it_as_an_arm_built_with_it(physics: str) -> None:
    # MuJoCo's payload is in its compiled model: mounted without a new one, the arm kept moving
    # as if empty, the adapter's homing law (for the payload mounted) held it off its line, and
    # the bare MuJoCo graph's reset after the first payload change never reached the start.
    from weightlift_ros.mjsim.plant import MujocoPlant

    factory: PlantFactory = MujocoPlant if physics == "mujoco" else Plant
    rig = started(bare=True, plant_factory=factory)
    commands = np.random.default_rng(7).uniform(-30, 30, size=(200, 3))
    for u in commands[:100]:
        rig.step(list(u))
    _, q, qd, _ = rig.newest()
    rig.core.mount(1.5)
    n = len(rig.samples)
    for u in commands[100:]:
        rig.step(list(u))
    plant = factory(WORLD, 1.5, events=False)
    plant.set_state(q, qd)
    expect = [(q, qd, commands[99])]
    for u in commands[100:]:
        plant.apply(u)
        expect.append((*plant.measured(), plant.applied.copy()))
    assert_samples_equal(rig, expect, rig.samples[n - 1:])
    with pytest.raises(ValueError, match="payload_mass"):
        rig.core.mount(-1.0)


# --- realtime ----------------------------------------------------------------------------------
def test_realtime_steps_at_each_deadline_holding_the_newest_command() -> None:
    rig = started("realtime")
    core = rig.core
    assert core.until_deadline() == DT                  # the first step one dt after the start
    rig.ticks(5)
    rig.send([1.0, 0.0, 0.0])
    rig.send([2.0, 0.0, 0.0])                           # the newest of those waiting counts
    rig.ticks(3)
    # taken while waiting for the deadline, too
    rig.clock.advance(core.until_deadline() // 2)
    rig.send([3.0, 0.0, 0.0])
    core.take_commands()
    rig.ticks(2)
    assert rig.stamps() == [k * DT for k in range(11)]
    assert rig.efforts()[:, 0].tolist() == [0.0] * 6 + [2.0] * 3 + [3.0] * 2
    s = rig.status()
    assert (s["late_ticks"], s["overruns"], s["watchdog_trips"]) == (0, 0, 0)
    assert rig.core.statuses()[2].message == "commands fresh"


def test_late_ticks_are_caught_up_and_counted_and_a_long_stall_re_anchors() -> None:
    rig = started("realtime")
    core = rig.core
    rig.ticks(3)
    rig.clock.advance(DT + 5 * DT)                      # the loop woke 5 dt late
    assert rig.catch_up() == 6                          # every step it owed, at once
    # late: the ticks that came more than a dt after their deadline (the last two did not)
    assert core.late_ticks == 4 and core.overruns == 0
    assert rig.stamps()[-1] == 9 * DT                   # sim time exact, no sample skipped
    # a stall past MAX_LAG (a suspended process): one step, then the deadlines start again
    rig.clock.advance(driver.MAX_LAG_NS + 10 * DT)
    assert rig.catch_up() == 1
    assert core.overruns == 1 and core.late_ticks == 5
    assert core.until_deadline() == DT
    rig.ticks(2)
    assert np.all(np.diff(rig.stamps()) == DT)
    assert rig.status()["overruns"] == 1


def test_the_watchdog_zeroes_a_stale_command_and_recovers_on_a_fresh_one() -> None:
    rig = started("realtime", watchdog_ms=50)
    core = rig.core
    rig.ticks(2)
    rig.send([1.5, 0.0, 0.0])
    rig.ticks(1)
    sent_at = core.cmd_time
    assert sent_at is not None
    # zero-order hold until the command is older than the timeout
    while rig.clock.now + DT - sent_at <= 50 * MS:
        rig.ticks(1)
    assert rig.newest()[3].tolist() == [1.5, 0.0, 0.0] and core.watchdog_trips == 0
    rig.ticks(1)
    assert rig.newest()[3].tolist() == [0.0, 0.0, 0.0]
    [trip] = [e for e in rig.events if e.name == contract.WATCHDOG_STATUS]
    assert trip == Status(contract.WATCHDOG_STATUS, WARN, "watchdog: no command for 0.05 s, "
                          "torque zeroed", {"watchdog_trips": 1, "stamp_ns": rig.stamps()[-1]})
    rig.ticks(100)                                      # still silent: one trip, zero held
    assert core.watchdog_trips == 1 and rig.newest()[3].tolist() == [0.0, 0.0, 0.0]
    s = core.statuses()
    assert (s[0].level, s[0].message, s[2].level, s[2].message) == (
        WARN, "watchdog: torque zeroed", WARN, "torque zeroed")
    assert s[2].values["watchdog_active"] is True
    # a fresh command: applied at once, the watchdog clear
    rig.send([0.0, 2.0, 0.0])
    rig.ticks(1)
    assert rig.newest()[3].tolist() == [0.0, 2.0, 0.0] and not core.watchdog_tripped
    assert core.statuses()[2].level == OK
    # commands 20 ms apart (under the 50 ms timeout): the torque never drops
    for _ in range(10):
        rig.ticks(20)
        rig.send([0.0, 2.0, 0.0])
    assert np.all(rig.efforts()[-200:, 1] == 2.0)
    rig.ticks(60)                                       # silent again: the second trip
    assert core.watchdog_trips == 2 and core.watchdog_tripped
    # a new timeout applies from the next tick on
    core.watchdog_ns = 5 * MS
    rig.send([1.0, 1.0, 1.0])
    rig.ticks(10)
    assert core.watchdog_trips == 3
    assert rig.status()["watchdog_timeout_s"] == pytest.approx(0.005)


def test_the_watchdog_does_not_trip_before_the_first_command_or_after_a_reset() -> None:
    rig = started("realtime", watchdog_ms=5)
    rig.ticks(100)
    assert rig.core.watchdog_trips == 0                 # no command yet: zero torque, no trip
    rig.send([1.0, 0.0, 0.0])
    rig.ticks(10)
    assert rig.core.watchdog_trips == 1 and rig.core.watchdog_tripped
    rig.core.reset(0.0, None)
    assert not rig.core.watchdog_tripped
    rig.ticks(100)
    assert rig.core.watchdog_trips == 1
    assert rig.core.statuses()[3].values == {"resets": 2, "t0_ns": rig.core.epoch_ns}


def test_a_protective_stop_in_realtime_zeroes_the_held_command_until_reset() -> None:
    k = steps_to_joint_limit()
    rig = started("realtime", watchdog_ms=10_000)
    rig.send(ELBOW_PUSH)
    rig.ticks(k + 100)
    [stop] = [e for e in rig.events if e.values.get(contract.EVENT)]
    assert stop.values == {**contract.event_values("joint_limit", k * DT), "protective_stops": 1}
    assert rig.newest()[3].tolist() == [0.0, 0.0, 0.0]
    rig.core.reset(0.0, None)
    rig.send([0.0, 0.5, 0.0])
    rig.ticks(1)
    assert rig.newest()[3].tolist() == [0.0, 0.5, 0.0]
    assert rig.status()["protective_stop"] == ""


# --- status values ------------------------------------------------------------------------------
def test_the_four_statuses_have_stable_names_levels_and_no_event_key() -> None:
    rig = started("realtime")
    statuses = rig.core.statuses(rt_priority=40, command_publishers=2)
    assert [s.name for s in statuses] == list(contract.DRIVER_STATUSES)
    assert [s.level for s in statuses] == [OK] * 4
    assert all(contract.EVENT not in s.values for s in statuses)
    v = statuses[0].values
    assert list(v) == [
        "mode", "physics", "achieved_rate_hz", "period_mean_ms", "period_p99_ms",
        "real_time_factor", "watchdog_trips", "watchdog_active", "watchdog_timeout_s",
        "rejected_commands", "commands", "protective_stop", "steps", "t0_ns", "stamp_ns",
        contract.PAYLOAD_MASS, "late_ticks", "overruns", "rt_priority", "ignored_commands",
        "command_publishers", "recorder_waits", "recorder_timeouts"]
    assert (v["mode"], v["physics"], v["rt_priority"], v["command_publishers"]) == (
        "realtime", "core", 40, 2)
    assert statuses[3].message == "1 resets"
    rig.core.deactivate()
    assert rig.core.statuses(rt_priority=40)[0].values["rt_priority"] == 0


def test_the_rate_and_period_figures_come_from_the_step_times() -> None:
    rig = started("realtime")
    rig.core.period_stats()                             # from now on
    rig.ticks(1000)                                     # 1 s of arm time at 1 ms
    rate, mean, p99 = rig.core.period_stats()
    assert rate == pytest.approx(1000.0, rel=1e-3)
    assert mean == pytest.approx(1.0) and p99 == pytest.approx(1.0)
    rate, mean, p99 = rig.core.period_stats()           # nothing since the last read
    assert math.isnan(mean) and math.isnan(p99)
    assert rig.status()["real_time_factor"] == 0.0


# --- the MuJoCo plant behind the same core -------------------------------------------------------
def test_the_core_steps_the_mujoco_plant_as_the_plant_alone_does() -> None:
    from weightlift_ros.mjsim.plant import MujocoPlant

    rig = started(plant_factory=MujocoPlant, payload=0.5)
    commands = np.random.default_rng(5).uniform(-30, 30, size=(100, 3))
    for u in commands:
        rig.step(list(u))
    assert_samples_equal(rig, reference(commands, 0.5, plant_factory=MujocoPlant), rig.samples)
    assert rig.status()["physics"] == "mujoco"


def test_an_unknown_mode_is_refused_with_the_allowed_ones() -> None:
    with pytest.raises(ValueError, match="mode: expected one of realtime, lockstep, got 'fast'"):
        Rig("fast")


# --- the node's translations (no process) -----------------------------------------------------
def test_statuses_become_diagnostic_messages_with_the_driver_s_hardware_id() -> None:
    from diagnostic_msgs.msg import DiagnosticStatus

    from weightlift_ros.nodes import diagnostics

    rig = started()
    msg = diagnostics.array(rig.core.stamp_ns + 1_500_000_000, rig.core.statuses())
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (1, 500_000_000)
    assert [s.name for s in msg.status] == list(contract.DRIVER_STATUSES)
    assert all(s.hardware_id == contract.DRIVER_NODE for s in msg.status)
    assert msg.status[0].level == DiagnosticStatus.OK
    kv = {v.key: v.value for v in msg.status[0].values}
    assert (kv["watchdog_active"], kv["period_mean_ms"], kv["watchdog_timeout_s"], kv["steps"]) == (
        "false", "nan", "0.05", "0")
    stop = diagnostics.message(status_event := Status(contract.PROTECTIVE_STOP_STATUS, ERROR, "x",
                                                      contract.event_values("contact:a", 7)))
    assert stop.level == DiagnosticStatus.ERROR and status_event.level == ERROR
    assert contract.events_in([stop]) == [(7, "contact:a")]


def test_the_driver_parameters_are_checked_against_their_ranges() -> None:
    from rclpy.parameter import Parameter

    from weightlift_ros.nodes import driver_params

    bad = {"payload_mass": 120.0, "noise_q_std": -0.5, "noise_qd_std": 2.0, "noise_seed": -1,
           "watchdog_timeout": 0.0, "marker_period": math.nan}
    for name, value in bad.items():
        result = driver_params.check([Parameter(name, value=value)])
        assert not result.successful and name in result.reason, (name, result.reason)
    assert driver_params.check([Parameter("noise_seed", value=True)]).successful is False
    good = [Parameter("payload_mass", value=2.5), Parameter("noise_seed", value=7),
            Parameter("watchdog_timeout", value=0.05)]
    assert driver_params.check(good).successful
