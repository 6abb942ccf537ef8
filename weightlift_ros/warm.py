"""Compile the core's formulas into numba's on-disk cache once, at set-up, as pip compiles
bytecode: ``python -m weightlift_ros.warm`` the graph's (the plant's step and the trial kernel, 6 s:
``make run``), with ``--all`` also the homing move with its retrace and the batched env step (10 s
more: ``make setup``, for the tests and the bare arm). Every process that first needs one would
otherwise compile it - each node of the first graph, each test worker.

Each runs through the callers that use it (a trial, a homing move from that trial's end), so
numba compiles the signatures they call with; nothing here is kept."""

from __future__ import annotations

import numpy as np

from weightlift_ros.dynamics import forward_dynamics, inverse_dynamics
from weightlift_ros.engine.imitation import imitation_program
from weightlift_ros.engine.kernel import Kernel
from weightlift_ros.engine.trial import run_trial
from weightlift_ros.model.config import load_parameters
from weightlift_ros.model.world import World
from weightlift_ros.sim.geometry import clearance_at, joint_points
from weightlift_ros.sim.homing import HomingMove, HomingSpec
from weightlift_ros.sim.plant import Plant
from weightlift_ros.sim.retrace import JointPath


def warm(everything: bool = False) -> None:
    world, z = World.load(), np.zeros(3)
    program = imitation_program(world)                 # a trial on the plant, step by step
    Kernel(world).evaluate(program, 0.5)               # the compiled trial
    forward_dynamics(z, z, z, 0.0), inverse_dynamics(z, z, z, 0.0)
    model, arena = world.arm.packed(), world.arena.packed()
    joint_points(model, z)
    if not everything:
        return
    clearance_at(model, arena, z)
    # a reset of the bare arm: the trial's path retraced to the start (driver_adapter)
    params = load_parameters("nodes.yaml", "driver_adapter")
    spec = HomingSpec.from_parameters(lambda name: float(params[name]))
    t = run_trial(world, program, 0.0, record=True)
    assert t.trajectory is not None
    path = JointPath(model, arena, spec.clearance)
    path.restart(t.trajectory.q[0], t.trajectory.qd[0])
    for q, qd in zip(t.trajectory.q[1:], t.trajectory.qd[1:], strict=True):
        path.add(q, qd)
    plant = Plant(world, 0.0, events=False)
    plant.set_state(t.trajectory.q[-1], t.trajectory.qd[-1])
    move = HomingMove(world.arm, world.task.start, 0.0, spec, world.arena, path)
    while (tau := move.answer(plant.k * plant.step_ns, plant.q, plant.qd)) is not None:
        plant.apply(tau)
    try:            # the Gymnasium envs' batched step (the `rl` extra: the tests' set)
        from weightlift_ros.envs.vector import TorqueVectorEnv
    except ImportError:
        return
    env = TorqueVectorEnv(2)
    env.reset(seed=0)
    env.step(np.zeros((2, 3)))


if __name__ == "__main__":
    import sys

    warm(everything="--all" in sys.argv[1:])
