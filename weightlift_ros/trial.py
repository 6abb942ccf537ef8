"""One trial in-process, step by step, through the same objects the ROS graph uses: the driver's
:class:`~weightlift_ros.plant.Plant`, a policy's ``command`` and the :class:`TrialJudge`."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from .model import FloatArray, World, seconds
from .motor_program import MotorProgram, pd_torque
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


class ImitationPolicy:
    """The imitation trial (paper §3.2): PD to each via point in turn, then to the goal, each with
    W = I, switching when the largest joint position error falls below the convergence threshold.
    Records the switching times t*_i (time since the trial start at convergence)."""

    def __init__(self, world: World, via_points: FloatArray | None = None) -> None:
        vias = np.array([world.program.via_point] if via_points is None else via_points,
                        dtype=np.float64).reshape(-1, 3)
        self.targets = np.vstack([vias, np.array(world.task.goal)[None, :]])
        self.threshold = world.program.convergence_threshold
        self.kp = world.program.kp
        self.kv = world.program.kv
        self.limit = world.arm.torque_limit
        self.stage = 0
        self.switch_times: list[float] = []
        self._eye = np.eye(3)[None]
        self._never = np.array([np.inf])

    def command(self, t: float, q: FloatArray, qd: FloatArray, out: FloatArray) -> FloatArray:
        while (self.stage < len(self.targets)
               and np.max(np.abs(self.targets[self.stage] - q)) < self.threshold):
            self.switch_times.append(t)
            self.stage += 1
        target = self.targets[min(self.stage, len(self.targets) - 1)]
        pd_torque(t, q, qd, target[None, :], self._eye, self._never, target, self.kp, self.kv,
                  self.limit, out)
        return out


@dataclass(frozen=True)
class Imitation:
    switch_times: list[float]       # t*_1 .. t*_n; shorter if a stage never converged
    trial: Trial

    @property
    def complete(self) -> bool:
        return self.trial.result.success and len(self.switch_times) == len(self.trial_targets)

    trial_targets: tuple[int, ...] = ()


def imitate(world: World, via_points: FloatArray | None = None, record: bool = False) -> Imitation:
    """Run the imitation trial with no payload."""
    policy = ImitationPolicy(world, via_points)
    trial = run_trial(world, policy, 0.0, record=record)
    times = list(policy.switch_times)
    if trial.result.success and len(times) == len(policy.targets) - 1:
        # The goal region ends the trial before the goal controller's error fell below a threshold
        # that is tighter than the goal tolerance: entering the goal is its convergence.
        times.append(trial.result.duration)
    return Imitation(times, trial, tuple(range(len(policy.targets))))


def imitation_program(world: World, via_points: FloatArray | None = None) -> MotorProgram:
    """The motor program before learning: the imitation trial's switching times, W = I."""
    im = imitate(world, via_points)
    if not im.complete:
        raise RuntimeError(
            f"the imitation trial did not converge at every controller (outcome "
            f"{im.trial.result.outcome}, switch times {im.switch_times})")
    return MotorProgram.initial(world, im.switch_times, via_points)
