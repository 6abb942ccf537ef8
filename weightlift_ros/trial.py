"""One trial in-process, step by step, through the same objects the ROS graph uses: the driver's
:class:`~weightlift_ros.plant.Plant`, a policy's ``command`` and the :class:`TrialJudge`."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from .model import FloatArray, World, seconds
from .motor_program import SWITCH_TIME_RANGE, MotorProgram, pd_torque
from .noise import SensorNoise
from .plant import Plant
from .task import TrialJudge, TrialResult


class Policy(Protocol):
    def command(self, t: float, q: FloatArray, qd: FloatArray, out: FloatArray) -> FloatArray: ...


@dataclass(frozen=True)
class Trajectory:
    """Per sample k: time (s), measured q and qd, and the torque applied since sample k-1."""

    t: FloatArray
    q: FloatArray
    qd: FloatArray
    tau: FloatArray


@dataclass(frozen=True)
class Trial:
    result: TrialResult
    trajectory: Trajectory | None = None


def run_trial(world: World, policy: Policy, payload: float, noise: SensorNoise | None = None,
              record: bool = False) -> Trial:
    plant = Plant(world, payload, noise)
    judge = TrialJudge(world.task, 0)
    dt_ns = world.arm.dt_ns
    tau = np.zeros(3)
    q, qd = plant.measured()
    rows: list[tuple[float, FloatArray, FloatArray, FloatArray]] = []
    if record:
        rows.append((0.0, q, qd, plant.applied.copy()))
    judge.update(0, q, qd, plant.applied)
    while judge.result is None:
        policy.command(seconds(plant.k * dt_ns), q, qd, tau)
        event = plant.apply(tau)
        q, qd = plant.measured()
        stamp = plant.k * dt_ns
        if record:
            rows.append((seconds(stamp), q, qd, plant.applied.copy()))
        judge.update(stamp, q, qd, plant.applied, event)
    traj = None
    if record:
        traj = Trajectory(np.array([r[0] for r in rows]), np.array([r[1] for r in rows]),
                          np.array([r[2] for r in rows]), np.array([r[3] for r in rows]))
    return Trial(judge.result, traj)


def untimed_program(world: World, via_points: FloatArray | None = None) -> MotorProgram:
    """The program before learning as the imitation trial needs it: its targets, W = I, and
    switch times not yet known (set to the end of their range; the imitation trial switches on
    convergence and does not read them)."""
    n = MotorProgram.initial_targets(world, via_points).shape[0]
    return MotorProgram.initial(world, np.full(n, SWITCH_TIME_RANGE[1]), via_points)


class ImitationPolicy:
    """The imitation trial (paper §3.2): PD to each target in turn (the via points, then the goal),
    each with W = I, switching when the largest joint position error falls below the convergence
    threshold. Records the switching times t*_i (time since the trial start at convergence)."""

    def __init__(self, targets: FloatArray, kp: float, kv: float, torque_limit: float,
                 threshold: float) -> None:
        self.targets = np.array(targets, dtype=np.float64).reshape(-1, 3)
        self.threshold = threshold
        self.kp = kp
        self.kv = kv
        self.limit = torque_limit
        self.stage = 0
        self.switch_times: list[float] = []
        self._eye = np.eye(3)[None]
        self._never = np.array([np.inf])

    @classmethod
    def of(cls, world: World, program: MotorProgram) -> ImitationPolicy:
        """Imitate ``program``'s targets with its kp, kv and saturation (its gains W and switch
        times are not used), at the world's convergence threshold."""
        return cls(program.targets, program.kp, program.kv, program.torque_limit,
                   world.program.convergence_threshold)

    @classmethod
    def for_world(cls, world: World, via_points: FloatArray | None = None) -> ImitationPolicy:
        """Through ``via_points`` (default: the world's via point) to the task's goal."""
        return cls.of(world, untimed_program(world, via_points))

    def command(self, t: float, q: FloatArray, qd: FloatArray, out: FloatArray) -> FloatArray:
        while (self.stage < len(self.targets)
               and np.max(np.abs(self.targets[self.stage] - q)) < self.threshold):
            self.switch_times.append(t)
            self.stage += 1
        target = self.targets[min(self.stage, len(self.targets) - 1)]
        pd_torque(t, q, qd, target[None, :], self._eye, self._never, target, self.kp, self.kv,
                  self.limit, out)
        return out

    def switch_times_of(self, result: TrialResult) -> list[float]:
        return imitation_switch_times(self.switch_times, len(self.targets), result)


def imitation_switch_times(converged: list[float], stages: int, result: TrialResult) -> list[float]:
    """t*_1 .. t*_n of a finished imitation trial of ``stages`` controllers, from the times at
    which they ``converged``; shorter if a stage never converged.

    The goal region may end the trial before the goal controller's error fell below a threshold
    tighter than the goal tolerance: entering the goal is then its convergence."""
    times = list(converged)
    if result.success and len(times) == stages - 1:
        times.append(result.duration)
    return times


@dataclass(frozen=True)
class Imitation:
    switch_times: list[float]       # t*_1 .. t*_n; shorter if a stage never converged
    trial: Trial
    stages: int                     # n: the via points and the goal

    @property
    def complete(self) -> bool:
        return self.trial.result.success and len(self.switch_times) == self.stages


def imitate(world: World, via_points: FloatArray | None = None, record: bool = False) -> Imitation:
    """Run the imitation trial with no payload."""
    policy = ImitationPolicy.for_world(world, via_points)
    trial = run_trial(world, policy, 0.0, record=record)
    return Imitation(policy.switch_times_of(trial.result), trial, len(policy.targets))


def imitation_program(world: World, via_points: FloatArray | None = None) -> MotorProgram:
    """The motor program before learning: the imitation trial's switching times, W = I."""
    im = imitate(world, via_points)
    if not im.complete:
        raise RuntimeError(
            f"the imitation trial did not converge at every controller (outcome "
            f"{im.trial.result.outcome}, switch times {im.switch_times})")
    return MotorProgram.initial(world, im.switch_times, via_points)
