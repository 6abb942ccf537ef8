"""Golden numbers: a change of the physics, the step order, the contact test, the controller or
the judge shows up here.

The literals were computed once, with the default config (config/arm.yaml: explicit Euler,
dt = 1 ms, 5 deg convergence threshold; config/arena.yaml: 0.05 m capsules), by

    .venv/bin/python -c "from weightlift_ros.model.world import World; \
        from weightlift_ros.engine.imitation import imitation_program; \
        from weightlift_ros.engine.trial import run_trial; w = World.load(); \
        p = imitation_program(w); print(p.switch_times, \
        [repr(run_trial(w, p, m).result) for m in (0.0, 0.5)])"

(`weightlift trial --policy imitation --payload 0.5 --json` prints the same). If the physics is
changed on purpose, recompute them the same way and say why in docs/calibration.md.
"""

from __future__ import annotations

import numpy as np
import pytest

from weightlift_ros.engine.imitation import imitate, imitation_program
from weightlift_ros.engine.kernel import Kernel
from weightlift_ros.engine.trial import run_trial
from weightlift_ros.model.world import World
from weightlift_ros.sim.dynamics import forward_dynamics

WORLD = World.load()

# (payload kg, outcome, samples after the start, cost Nm*s)
GOLDEN = [
    (0.0, "goal", 2210, 228.6388471106368),
    (0.5, "goal", 2748, 312.20681247353036),
]


def test_imitation_switch_times() -> None:
    assert imitate(WORLD).switch_times == pytest.approx([1.249, 2.158], abs=1e-12)


@pytest.mark.parametrize(("payload", "outcome", "steps", "cost"), GOLDEN)
def test_imitation_program_cost(payload: float, outcome: str, steps: int, cost: float) -> None:
    program = imitation_program(WORLD)
    r = run_trial(WORLD, program, payload).result
    assert (r.outcome, r.steps) == (outcome, steps)
    assert r.cost == pytest.approx(cost, rel=1e-9)
    # the compiled kernel (the learning runs' evaluator) gives the same number
    k = Kernel(WORLD).evaluate(program, payload)[0]
    assert (k.outcome, k.steps) == (outcome, steps)
    assert k.cost == pytest.approx(cost, rel=1e-9)


def test_forward_dynamics_value() -> None:
    # one state, computed once by forward_dynamics itself after it matched Pinocchio and MuJoCo
    # (test_dynamics.py) to 1e-9
    qdd = forward_dynamics(np.array([0.3, -1.2, 2.0]), np.array([1.0, -2.0, 0.5]),
                           np.array([10.0, -5.0, 2.0]), 0.75)
    np.testing.assert_allclose(qdd, [4.849774465082181, -4.072243289385974, -14.421416932798255],
                               rtol=1e-12)
