"""The imitation program of config/*.yaml's world, computed once per test process: five test
modules used it at import, each paying a trial for it at every worker's collection."""

from __future__ import annotations

import functools

from weightlift_ros.engine.imitation import imitation_program
from weightlift_ros.model.world import World
from weightlift_ros.policy.motor_program import MotorProgram


@functools.cache
def imitation() -> MotorProgram:
    """The default world's imitation program (MotorProgram is frozen with read-only arrays: one
    object can be shared)."""
    return imitation_program(World.load())
