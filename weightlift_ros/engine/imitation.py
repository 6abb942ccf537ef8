"""The imitation trial in-process (paper §3.2): the initial motor program's switching times."""

from __future__ import annotations

from dataclasses import dataclass

from weightlift_ros.engine.trial import PlantFactory, Trial, run_trial
from weightlift_ros.model.units import FloatArray
from weightlift_ros.model.world import World
from weightlift_ros.policy.imitation import ImitationPolicy
from weightlift_ros.policy.motor_program import MotorProgram
from weightlift_ros.sim.plant import Plant


@dataclass(frozen=True)
class Imitation:
    switch_times: list[float]       # t*_1 .. t*_n; shorter if a stage never converged
    trial: Trial
    stages: int                     # n: the via points and the goal

    @property
    def complete(self) -> bool:
        return self.trial.result.success and len(self.switch_times) == self.stages


def imitate(world: World, via_points: FloatArray | None = None, record: bool = False,
            plant_factory: PlantFactory = Plant) -> Imitation:
    """Run the imitation trial with no payload."""
    policy = ImitationPolicy.for_world(world, via_points)
    trial = run_trial(world, policy, 0.0, record=record, plant_factory=plant_factory)
    return Imitation(policy.switch_times_of(trial.result), trial, len(policy.targets))


def imitation_program(world: World, via_points: FloatArray | None = None,
                      plant_factory: PlantFactory = Plant) -> MotorProgram:
    """The motor program before learning: the imitation trial's switching times, W = I."""
    im = imitate(world, via_points, plant_factory=plant_factory)
    if not im.complete:
        raise RuntimeError(
            f"the imitation trial did not converge at every controller (outcome "
            f"{im.trial.result.outcome}, switch times {im.switch_times})")
    return MotorProgram.initial(world, im.switch_times, via_points)
