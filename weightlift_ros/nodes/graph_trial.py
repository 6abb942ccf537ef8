"""Trials over the graph, as the learner runs them (docs/running.md, "One trial"): configure and
reset the driver, set the policy, record and judge live, stop the controller, let the streams
settle, judge the recording; in lockstep, check that the transport lost nothing, and retry a trial
that did (or timed out, or lost a service) up to ``trial_retries`` times. A lockstep trial with a
lost message is never kept: after the retries the run fails."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

from weightlift_ros.model.world import World
from weightlift_ros.nodes.clients import ControllerClient, DriverClient
from weightlift_ros.nodes.errors import CallError, Interrupted, LearnerError, Unrepeatable
from weightlift_ros.nodes.recorder import Recorder, TrialRecording
from weightlift_ros.policy.motor_program import MotorProgram
from weightlift_ros.rosio import contract
from weightlift_ros.sim.judge import TrialResult
from weightlift_ros.sim.noise import SensorNoise

T = TypeVar("T")


class LostMessages(LearnerError):
    """The transport lost messages of a lockstep trial: the trial is run again, never recorded."""


@dataclass
class GraphTrial:
    """One trial over the graph: its judgement, what was recorded, the controller's stop answer."""

    result: TrialResult
    recording: TrialRecording
    stop: contract.StopAnswer | None
    noise: SensorNoise
    wall_time: float


class GraphTrials:
    """Runs trials over the graph through the driver and controller clients and the recorder;
    ``param`` reads the learner's parameters (``trial_timeout``, ``settle_time``,
    ``trial_retries``, ``retry_lost_samples``) when they are needed."""

    def __init__(self, world: World, record: tuple[str, ...], driver: DriverClient,
                 controller: ControllerClient, recorder: Recorder, stop_event: Any,
                 param: Callable[[str], Any], logger: Any) -> None:
        self.world = world
        self.record = record
        self.driver = driver
        self.controller = controller
        self.recorder = recorder
        self.stop_event = stop_event
        self.p = param
        self.logger = logger
        self.mode = contract.UNKNOWN_MODE

    def run(self, label: str, payload: float, noise: SensorNoise, program: MotorProgram,
              imitation: bool = False) -> GraphTrial:
        """One trial over the graph, started by ``~/start_trial`` (or ``~/start_imitation``)."""
        t_start = time.monotonic()
        self.driver.configure(payload, noise)
        t0_reset = self.driver.reset()
        self.controller.set_policy(program)
        rec = TrialRecording(self.world.task, self.record, t0_reset, self.world.arm.dt_ns)
        self.recorder.current = rec
        stop: contract.StopAnswer | None = None
        try:
            self.controller.start(imitation)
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
            try:
                # Also when interrupted: leave no controller driving the arm.
                stop = self.controller.stop(interruptible=not self.stop_event.is_set())
            except (CallError, Interrupted):
                if not self.stop_event.is_set():
                    raise
            settled = self._settle(rec, None if stop is None else stop.answered)
            self.recorder.current = None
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
        done = GraphTrial(result, rec, stop, noise, time.monotonic() - t_start)
        if rec.missing and self.mode == "lockstep":
            # Flow control (contract.FLOW_WINDOW) makes this a recorder that stayed silent past
            # the driver's timeout: a lockstep trial is deterministic, so it is run again rather
            # than judged with a hole in it (a lost goal sample or event would change the search).
            answered = "?" if stop is None else stop.answered
            raise LostMessages(f"{label}: messages lost in transport ({lost_samples} samples, "
                               f"{lost_commands} commands: {samples} samples and {rec.commands} "
                               f"commands recorded, {answered} answered, "
                               f"{'settled' if settled else 'not settled'})")
        return done

    def _settle(self, rec: TrialRecording, answered: int | None) -> bool:
        """Keep recording after stop until what was sent before it has arrived. In lockstep the
        controller's stop answer says how many samples it answered: wait for that many commands
        and the sample after the last one, then for ``settle_time`` of quiet (late events). With a
        driver that streams on (realtime), record ``settle_time`` more. False: it gave up."""
        settle = self.p("settle_time")
        t_stop = time.monotonic()
        if self.mode != "lockstep":
            time.sleep(settle)
            return True
        limit = t_stop + max(5.0, 20 * settle)
        while not self.stop_event.is_set():
            now = time.monotonic()
            if now > limit:
                return False
            complete = answered is None or (
                rec.commands >= answered and rec.samples_since_start() >= answered + 1)
            if complete and now - rec.last_add >= settle:
                return True
            time.sleep(min(settle, 0.005) or 0.001)
        return False

    def with_retries(self, label: str, run: Callable[[], T]) -> T:
        """``run()`` with up to ``trial_retries`` retries of a trial that timed out, lost its
        services or lost messages (only while ``retry_lost_samples``); a lockstep trial that lost
        messages in its last try ends the run."""
        tries = self.p("trial_retries") + 1
        for i in range(tries):
            try:
                return run()
            except (LearnerError, CallError) as e:
                lost = isinstance(e, LostMessages)
                final = i + 1 >= tries or (lost and not self.p("retry_lost_samples"))
                if lost and final:
                    raise LearnerError(
                        f"{e}, {i + 1} of {i + 1} tries; a lockstep trial is recorded only "
                        f"whole, so the run stops (trial_retries, retry_lost_samples; see "
                        f"docs/running.md, \"Lost messages\")") from None
                if isinstance(e, Unrepeatable) or final:
                    raise
                self.logger.warning(f"{e}; retrying {label} ({i + 1}/{tries - 1})")
        raise AssertionError("unreachable")
