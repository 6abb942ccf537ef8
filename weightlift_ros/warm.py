"""Compile the core's formulas into numba's on-disk cache once, at set-up, as pip compiles
bytecode. ``python -m weightlift_ros.warm [PART ...]`` compiles the parts named (default:
``graph``): ``graph`` the graph's (the plant's step and the trial kernel, 6 s: ``make run``),
``homing`` the bare arm's reset (the homing move with its retrace, and the trial it retraces:
14 s alone, 10 s after ``graph``), ``envs`` the Gymnasium envs' batched step (2 s; needs the
``rl`` extra). Every process that first needs one would otherwise compile it - each node of the
first graph, each test worker. ``make setup`` runs the parts in separate processes at once: a
formula two of them need (the plant's step) is then compiled by both, and numba writes each
cache file whole, by rename.

Each runs through the callers that use it (a trial, a homing move from that trial's end), so
numba compiles the signatures they call with; nothing here is kept."""

from __future__ import annotations

import sys
from collections.abc import Callable

import numpy as np

from weightlift_ros.dynamics import forward_dynamics, inverse_dynamics
from weightlift_ros.engine.imitation import imitation_program
from weightlift_ros.engine.kernel import Kernel
from weightlift_ros.engine.trial import run_trial
from weightlift_ros.model.config import load_parameters
from weightlift_ros.model.world import World
from weightlift_ros.sim.geometry import clearance_at, joint_points
from weightlift_ros.sim.holdable import holdable_nodes
from weightlift_ros.sim.homing import HomingMove, HomingSpec
from weightlift_ros.sim.plant import Plant
from weightlift_ros.sim.retrace import JointPath


def warm_graph() -> None:
    world, z = World.load(), np.zeros(3)
    program = imitation_program(world)                 # a trial on the plant, step by step
    Kernel(world).evaluate(program, 0.5)               # the compiled trial
    forward_dynamics(z, z, z, 0.0), inverse_dynamics(z, z, z, 0.0)
    joint_points(world.arm.packed(), z)


def warm_homing() -> None:
    world, z = World.load(), np.zeros(3)
    program = imitation_program(world)
    model, arena = world.arm.packed(), world.arena.packed()
    clearance_at(model, arena, z)
    # a heavy end's planned way (sim/holdable.py): its grid of the postures the arm can be held in
    axis = np.array([0.0, 0.1])
    holdable_nodes(model, arena, axis, axis, axis, 1.0, 0.05, 40.0,
                   np.zeros((2, 2, 2), dtype=np.bool_), np.zeros(3))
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


def warm_envs() -> None:
    # the `rl` extra: the tests' set
    from weightlift_ros.envs.vector import TorqueVectorEnv

    env = TorqueVectorEnv(2)
    env.reset(seed=0)
    env.step(np.zeros((2, 3)))


PARTS: dict[str, Callable[[], None]] = {"graph": warm_graph, "homing": warm_homing, "envs": warm_envs}


def main(argv: list[str] | None = None) -> int:
    names = sys.argv[1:] if argv is None else argv
    unknown = [n for n in names if n not in PARTS]
    if unknown:
        print(f"warm: unknown part {unknown[0]!r}; the parts are {', '.join(PARTS)}", file=sys.stderr)
        return 2
    for name in names or ["graph"]:
        PARTS[name]()
    return 0


if __name__ == "__main__":
    sys.exit(main())
