"""One trial in-process, step by step, through the same objects the ROS graph uses: the driver's
:class:`~weightlift_ros.sim.plant.Plant`, a policy's ``command`` and the :class:`TrialJudge`."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from weightlift_ros.model.units import FloatArray, seconds
from weightlift_ros.model.world import World
from weightlift_ros.sim.judge import TrialJudge, TrialResult
from weightlift_ros.sim.noise import SensorNoise
from weightlift_ros.sim.plant import Plant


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


# Builds the arm a trial runs on: the core's Plant, or another with its interface (mjsim).
# (world, payload, noise, events=...): Plant or MujocoPlant (mjsim/plant.py)
PlantFactory = Callable[..., Plant]


def run_trial(world: World, policy: Policy, payload: float, noise: SensorNoise | None = None,
              record: bool = False, plant_factory: PlantFactory = Plant,
              start: tuple[FloatArray, FloatArray] | None = None) -> Trial:
    """``start``: the true (q, qd) at t = 0 instead of the task's start at rest (a trial after
    a homing move that ended within its tolerance, docs/interfaces.md "A bare arm")."""
    plant = plant_factory(world, payload, noise)
    if start is not None:
        plant.set_state(*start)
    judge = TrialJudge(world.task, 0)
    dt_ns = plant.step_ns           # dt / arm.substeps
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
