"""The imitation policy (paper §3.2): PD to each target in turn with W = I, switching on
convergence, recording the switching times t*_i."""

from __future__ import annotations

import numpy as np

from weightlift_ros.model.units import FloatArray
from weightlift_ros.model.world import World
from weightlift_ros.policy.motor_program import SWITCH_TIME_RANGE, MotorProgram, pd_torque
from weightlift_ros.sim.judge import TrialResult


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
