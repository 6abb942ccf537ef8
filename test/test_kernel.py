"""The compiled trial kernel against the step-by-step in-process trial (trial.run_trial), and the
speed-ups inside the shared formulas against their plain definitions.

The kernel shares code with the core: it calls the same numba formulas (dynamics.step_sc,
geometry.step_event_sc, motor_program.pd_torque, plant.saturate, task.in_goal/effort_increment)
that Plant.apply and TrialJudge call. These tests prove the equality the docs claim: same outcome,
same step count, cost and effort to 1e-9 (in practice bit for bit), also with sensor noise and
with the formulas interpreted as pure Python (NUMBA_DISABLE_JIT=1).
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from weightlift_ros.engine.imitation import imitation_program
from weightlift_ros.engine.kernel import Kernel
from weightlift_ros.engine.trial import run_trial
from weightlift_ros.model.world import World
from weightlift_ros.policy.motor_program import MotorProgram
from weightlift_ros.sim import geometry
from weightlift_ros.sim.dynamics import _rnea, bias_torques, forward_dynamics, mass_matrix
from weightlift_ros.sim.judge import TrialResult
from weightlift_ros.sim.noise import SensorNoise

REPO = Path(__file__).resolve().parent.parent
GOLDEN_COST = 228.6388471106368     # the imitation program at 0 kg (core issue)
KINDS = ("goal", "timeout", "joint_limit", "contact:striped_obstacle",
         "contact:support_structure", "contact:self")


@cache
def world() -> World:
    return World.load()


@cache
def imitation() -> MotorProgram:
    return imitation_program(world())


def assert_same(a: TrialResult, b: TrialResult) -> None:
    assert a.outcome == b.outcome
    assert a.steps == b.steps
    assert abs(a.cost - b.cost) <= 1e-9
    assert abs(a.effort - b.effort) <= 1e-9
    assert abs(a.duration - b.duration) <= 1e-12


@cache
def perturbed_cases() -> list[tuple[MotorProgram, float]]:
    """Perturbed random programs (pinned seed) at random payloads: the first three of every
    outcome kind among 400 candidates."""
    p0 = imitation()
    kernel = Kernel(world())
    rng = np.random.default_rng(2024)
    picked: dict[str, list[tuple[MotorProgram, float]]] = {}
    for i in range(400):
        sigma = (0.05, 0.2, 0.5)[i % 3]
        prog = p0.with_pd(np.clip(p0.pd_vector() + rng.normal(0, sigma, 24), -6, 6)).with_timing(
            np.clip(p0.switch_times + rng.normal(0, 0.2, 2), 0, 10))
        payload = float(rng.uniform(0, 5))
        outcome = kernel.evaluate(prog, payload)[0].outcome
        if len(picked.setdefault(outcome, [])) < 3:
            picked[outcome].append((prog, payload))
    assert set(KINDS) <= set(picked), f"outcome kinds missing from the pinned set: {set(picked)}"
    return [c for kind in KINDS for c in picked[kind]]


def test_golden_imitation_trial() -> None:
    r, _ = Kernel(world()).evaluate(imitation(), 0.0)
    assert r.outcome == "goal" and r.steps == 2210
    assert abs(r.cost - GOLDEN_COST) <= 1e-12


@pytest.mark.parametrize("name", ["imitation-0", "imitation-0.5", "imitation-1", "imitation-5",
                                  "single-pd-0", "single-pd-free-0", "single-pd-free-1"])
def test_named_cases(name: str) -> None:
    policy, payload = name.rsplit("-", 1)
    w = world()
    if policy == "single-pd-free":
        w = World.load(obstacles=False)
        program = MotorProgram.single_pd(w)
    elif policy == "single-pd":
        program = MotorProgram.single_pd(w)
    else:
        program = imitation()
    a, _ = Kernel(w).evaluate(program, float(payload))
    b = run_trial(w, program, float(payload)).result
    assert_same(a, b)


def test_perturbed_programs_every_outcome_kind() -> None:
    kernel = Kernel(world())
    seen = set()
    for prog, payload in perturbed_cases():
        a, _ = kernel.evaluate(prog, payload)
        assert_same(a, run_trial(world(), prog, payload).result)
        seen.add(a.outcome)
    assert seen == set(KINDS)


@pytest.mark.parametrize("q_std,qd_std", [(0.01, 0.0), (0.0, 0.1), (0.02, 0.2)])
def test_with_sensor_noise(q_std: float, qd_std: float) -> None:
    kernel = Kernel(world())
    cases = [(imitation(), 0.0), (imitation(), 0.5), *perturbed_cases()[::4]]
    for seed, (prog, payload) in enumerate(cases):
        noise = SensorNoise(q_std, qd_std, seed)
        a, _ = kernel.evaluate(prog, payload, noise)
        assert_same(a, run_trial(world(), prog, payload, noise).result)


def test_recorded_trajectory_matches() -> None:
    noise = SensorNoise(0.01, 0.05, 7)
    a, rec = Kernel(world()).evaluate(imitation(), 0.25, noise, record=True)
    b = run_trial(world(), imitation(), 0.25, noise, record=True)
    assert rec is not None and b.trajectory is not None
    assert rec.shape == (a.steps + 1, 10)
    assert np.array_equal(rec[:, 0], b.trajectory.t)
    assert np.array_equal(rec[:, 1:4], b.trajectory.q)
    assert np.array_equal(rec[:, 4:7], b.trajectory.qd)
    assert np.array_equal(rec[:, 7:10], b.trajectory.tau)


_PURE = """
import json, sys
import numba
assert numba.config.DISABLE_JIT
from weightlift_ros.engine.kernel import Kernel
from weightlift_ros.model.world import World
from weightlift_ros.policy.motor_program import MotorProgram
from weightlift_ros.sim.noise import SensorNoise
from weightlift_ros.engine.trial import run_trial
w = World.load()
out = []
for c in json.load(sys.stdin):
    p = MotorProgram.from_json(c["program"])
    n = SensorNoise(*c["noise"]) if c["noise"] else None
    out.append([run_trial(w, p, c["payload"], n).result.as_dict(),
                Kernel(w).evaluate(p, c["payload"], n)[0].as_dict()])
print(json.dumps(out))
"""


@pytest.mark.slow
def test_pure_python_path_equals_compiled() -> None:
    """NUMBA_DISABLE_JIT=1 runs the very same source uncompiled: the step loop and the kernel
    loop, interpreted, give the compiled kernel's results."""
    prog, payload = perturbed_cases()[KINDS.index("contact:support_structure") * 3]
    cases = [(imitation(), 0.0, None), (prog, payload, (0.01, 0.05, 3))]
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    proc = subprocess.run(
        [sys.executable, "-c", _PURE], cwd=REPO, env=env, capture_output=True, text=True,
        check=True, timeout=120,
        input=json.dumps([{"program": p.to_json(), "payload": m, "noise": n} for p, m, n in cases]))
    kernel = Kernel(world())
    for (p, m, n), (py_step, py_kernel) in zip(cases, json.loads(proc.stdout), strict=True):
        compiled = kernel.evaluate(p, m, SensorNoise(*n) if n else None)[0]
        for d in (py_step, py_kernel):
            assert_same(TrialResult(**d), compiled)
    assert abs(json.loads(proc.stdout)[0][0]["cost"] - GOLDEN_COST) <= 1e-12


def test_specialised_rnea_passes_are_bit_identical() -> None:
    """bias_torques and mass_matrix are _rnea with its exact zeros dropped: bit for bit equal."""
    model = world().arm.packed()
    rng = np.random.default_rng(5)
    for _ in range(3000):
        sc: list[float] = []
        for a in np.cumsum(rng.uniform(-7, 7, 3)):
            sc += [math.sin(a), math.cos(a)]
        w = rng.normal(0, 6, 3)
        payload = float(rng.choice([0.0, rng.uniform(0, 15)]))
        s1, c1, s2, c2, s3, c3 = sc
        assert bias_torques(model, s1, c1, s2, c2, s3, c3, w[0], w[1], w[2], 9.81, payload) == _rnea(
            model, s1, c1, s2, c2, s3, c3, w[0], w[1], w[2], 0.0, 0.0, 0.0, 9.81, payload)
        col = [_rnea(model, s1, c1, s2, c2, s3, c3, 0.0, 0.0, 0.0, *a, 0.0, payload)
               for a in ((1.0, 1.0, 1.0), (0.0, 1.0, 1.0), (0.0, 0.0, 1.0))]
        assert mass_matrix(model, s1, c1, s2, c2, s3, c3, payload) == (
            col[0][0], col[0][1], col[0][2], col[1][1], col[1][2], col[2][2])


def test_forward_dynamics_solves_inverse_dynamics() -> None:
    from weightlift_ros.sim.dynamics import inverse_dynamics

    rng = np.random.default_rng(9)
    for _ in range(50):
        q, qd, tau = rng.uniform(-3, 3, 3), rng.normal(0, 3, 3), rng.uniform(-50, 50, 3)
        qdd = forward_dynamics(q, qd, tau, 2.0)
        assert np.allclose(inverse_dynamics(q, qd, qdd, 2.0), tau, rtol=0, atol=1e-9)


def _contact_brute(model: np.ndarray, arena: np.ndarray, q: np.ndarray) -> int:
    """contact_at without its bounding-box early-outs: every distance test, in the same order."""
    x1, y1, x2, y2, x3, y3 = geometry.joint_points(model, q)
    r = arena[0, 0]
    for j in range(int(arena[0, 2])):
        for seg in ((0.0, 0.0, x1, y1), (x1, y1, x2, y2), (x2, y2, x3, y3)):
            if geometry.seg_rect_d2(*seg, *arena[1 + j]) <= r * r:
                return 3 + j
    if arena[0, 1] != 0.0 and geometry.seg_seg_d2(0.0, 0.0, x1, y1, x2, y2, x3, y3) <= 4 * r * r:
        return 2
    return 0


def test_contact_early_outs_change_no_decision() -> None:
    w = world()
    model, arena = w.arm.packed(), w.arena.packed()
    rng = np.random.default_rng(11)
    qs = rng.uniform(-math.pi, math.pi, (20000, 3)) * np.array([2.0, 1.0, 1.0])
    codes = [geometry.contact_at(model, arena, q) for q in qs]
    assert codes == [_contact_brute(model, arena, q) for q in qs]
    assert set(codes) == {0, 2, 3, 4}
    # configurations at the contact boundary: bisect between a free and a touching configuration
    free = [q for q, c in zip(qs, codes, strict=True) if c == 0][:150]
    touch = [q for q, c in zip(qs, codes, strict=True) if c != 0][:150]
    for a, b in zip(free, touch, strict=True):
        for _ in range(45):
            m = 0.5 * (a + b)
            if geometry.contact_at(model, arena, m) == 0:
                a = m
            else:
                b = m
        for q in (a, b, 0.5 * (a + b)):
            assert geometry.contact_at(model, arena, q) == _contact_brute(model, arena, q)


def test_the_noise_stream_is_one_generator_however_it_is_read() -> None:
    """The kernel reads noise rows in chunks on demand, the plant sample by sample: both are the
    rows of one seeded draw, bit for bit (the oracle: the whole table drawn at once)."""
    from weightlift_ros.sim.noise import NoiseStream

    noise = SensorNoise(0.02, 0.3, 12345)
    scale = np.array([0.02] * 3 + [0.3] * 3)
    ref = np.random.default_rng(12345).standard_normal((6144, 6)) * scale
    rows = NoiseStream(noise, 5001)
    for n in (1, 511, 512, 1023, 1024, 1025, 3000, 5001, 6000):
        got = rows.table(n)
        assert np.array_equal(got, ref[: min(n, 5001)])
    one_by_one = NoiseStream(noise)
    assert all(np.array_equal(one_by_one.sample(k), ref[k]) for k in range(6144))
