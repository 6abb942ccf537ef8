"""The homing move (weightlift_ros/sim/homing.py), in-process on the core's Plant as a bare arm:
its torque is the arm's inverse dynamics while unsaturated, stays within the limit, homes from
postures a trial ends in - also with the command several steps late, as over a realtime arm -
and fails with why when it cannot."""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest

from weightlift_ros.model.world import World
from weightlift_ros.sim.dynamics import inverse_dynamics
from weightlift_ros.sim.homing import HomingMove, HomingSpec, homing_torque
from weightlift_ros.sim.plant import Plant

WORLD = World.load()
START = np.array(WORLD.task.start)
SPEC = HomingSpec(frequency=4.0, damping=1.0, speed=2.0, position_tolerance=1e-3,
                  velocity_tolerance=1e-2, hold_ns=50_000_000, timeout_ns=30_000_000_000)


def home(q: tuple[float, ...], qd: tuple[float, ...], payload: float, delay: int = 0,
         spec: HomingSpec = SPEC) -> tuple[HomingMove, Plant]:
    plant = Plant(WORLD, payload, events=False)
    plant.set_state(np.array(q), np.array(qd))
    move = HomingMove(WORLD.arm, WORLD.task.start, payload, spec)
    pending: deque[np.ndarray] = deque(np.zeros(3) for _ in range(delay))
    while (tau := move.answer(plant.k * plant.step_ns, plant.q, plant.qd)) is not None:
        assert np.all(np.abs(tau) <= WORLD.arm.torque_limit)
        pending.append(tau.copy())
        plant.apply(pending.popleft())
    return move, plant


def test_the_torque_is_the_inverse_dynamics_of_the_law_while_unsaturated() -> None:
    rng = np.random.default_rng(1)
    out = np.zeros(3)
    for _ in range(20):
        q, qd, m = rng.uniform(-1, 1, 3), rng.uniform(-1, 1, 3), float(rng.uniform(0, 2))
        homing_torque(WORLD.arm.packed(), START, q, qd, 4.0, 1.0, 1e9, m, 1e9, out)
        want = inverse_dynamics(q, qd, 16.0 * (START - q) - 8.0 * qd, m, WORLD.arm)
        np.testing.assert_allclose(out, want, rtol=0, atol=1e-9)


@pytest.mark.parametrize("delay", [0, 10])
@pytest.mark.parametrize(("q", "qd", "payload"), [
    # the moves of several seconds of arm time, stepped sample by sample (2-5 s each): slow
    pytest.param((-np.pi, 0.0, 0.0), (0.0, 0.0, 0.0), 1.5,  # at the goal: falls and is caught
                 marks=pytest.mark.slow),
    pytest.param((-2.5, 2.6, -2.6), (3.0, -4.0, 5.0), 4.5,  # folded, moving, heavy
                 marks=pytest.mark.slow),
    ((1.0, 1.0, 1.0), (0.0, 0.0, 0.0), 0.0)])
def test_homes_from_where_trials_end_also_with_a_late_command(
        q: tuple[float, ...], qd: tuple[float, ...], payload: float, delay: int) -> None:
    move, plant = home(q, qd, payload, delay)
    assert move.homed_at is not None and not move.why
    assert np.max(np.abs(plant.q - START)) <= SPEC.position_tolerance
    assert np.max(np.abs(plant.qd)) <= SPEC.velocity_tolerance
    # done on the sample that ended it, after holding inside the tolerances
    assert move.homed_at == plant.k * plant.step_ns
    assert move.inside_since is not None and move.homed_at - move.inside_since >= SPEC.hold_ns


@pytest.mark.slow      # 30 s of arm time stepped sample by sample, as the adapter would (5-15 s)
def test_a_move_that_cannot_home_fails_and_says_why() -> None:
    # A heavy arm whose continuous shoulder went a half turn past the top: 50 Nm cannot lift
    # it back over the top.
    move, _ = home((-4.8, 0.0, 0.0), (0.0, 0.0, 0.0), 4.25)
    assert move.homed_at is None
    assert move.why.startswith("homing did not hold the start posture within 30 s of arm time")
    assert "largest joint error" in move.why
    # ... and a time-out too short for any move.
    short = HomingSpec(**{**SPEC.__dict__, "timeout_ns": 100_000_000})
    move, plant = home((-np.pi, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, spec=short)
    assert move.homed_at is None and "within 0.1 s" in move.why and plant.k == 100
