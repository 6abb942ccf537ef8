"""The motor program: PD switching and saturation, the parameter vectors, policy files, the
coupling measure C, and the imitation trial."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from weightlift_ros.engine.imitation import imitate, imitation_program
from weightlift_ros.model.world import World
from weightlift_ros.policy.coupling import coupling
from weightlift_ros.policy.imitation import ImitationPolicy
from weightlift_ros.policy.motor_program import GAIN_RANGE, MotorProgram, pd_torque

WORLD = World.load()
KP, KV = 1000.0, 250.0


def program(t1: float = 0.4, t2: float = 0.9) -> MotorProgram:
    """Three distinguishable controllers: PD1, PD2 with their own targets and gains, PD3 fixed."""
    targets = np.array([[0.1, 0.2, 0.3], [-0.3, 0.1, -0.2]])
    gains = np.array([np.diag([0.001, 0.002, 0.003]), np.full((3, 3), 0.0005)])
    return MotorProgram(targets=targets, gains=gains, switch_times=np.array([t1, t2]),
                        final_target=np.array([-math.pi, 0.0, 0.0]), kp=KP, kv=KV, torque_limit=50.0)


def pd(target: np.ndarray, w: np.ndarray, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    return np.clip(w @ (KP * (target - q) - KV * qd), -50.0, 50.0)


@pytest.mark.parametrize(("t", "active"), [
    (0.0, 0), (0.399, 0), (0.4, 1), (0.4 + 1e-12, 1), (0.899, 1), (0.9, 2), (3.0, 2)])
def test_switching(t: float, active: int) -> None:
    """PD1 while t < t1, PD2 while t1 <= t < t2, the final controller after."""
    p = program()
    q = np.array([0.05, -0.1, 0.2])
    qd = np.array([0.3, 0.0, -0.4])
    out = np.empty(3)
    i = pd_torque(t, q, qd, p.targets, p.gains, p.switch_times, p.final_target, KP, KV, 50.0, out)
    assert i == active
    expect = pd(p.final_target, np.eye(3), q, qd) if active == 2 else \
        pd(p.targets[active], p.gains[active], q, qd)
    np.testing.assert_allclose(out, expect, rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(p.command(t, q, qd), expect, rtol=1e-14, atol=1e-14)


def test_final_controller_is_not_the_learned_goal_controller() -> None:
    # PD3 is a fixed copy of the *initial* PD2: learning PD2 leaves it alone
    p = MotorProgram.initial(WORLD, [0.5, 1.0])
    learned = p.with_pd(p.pd_vector() + 0.1)
    q, qd = np.array([-3.0, 0.1, 0.0]), np.zeros(3)
    np.testing.assert_array_equal(learned.command(2.0, q, qd), p.command(2.0, q, qd))
    assert not np.allclose(learned.command(0.7, q, qd), p.command(0.7, q, qd))


def test_saturation() -> None:
    p = MotorProgram.initial(WORLD, [0.5, 1.0])
    q = p.targets[0] + np.array([3.0, -3.0, 0.0])
    tau = p.command(0.0, q, np.array([0.0, 0.0, 0.0001]))
    np.testing.assert_allclose(tau, [-50.0, 50.0, -0.025], rtol=1e-12)
    weak = p.replace_arrays(torque_limit=10.0)
    np.testing.assert_array_equal(weak.command(0.0, q, np.zeros(3)), [-10.0, 10.0, 0.0])


def test_coupled_gains_mix_joint_errors() -> None:
    # W = [[0, 1, 0], ...]: joint 1's torque follows joint 2's error
    p = MotorProgram.initial(WORLD, [1.0, 2.0])
    w = np.zeros((2, 3, 3))
    w[0, 0, 1] = w[0, 1, 0] = w[0, 2, 2] = 1.0
    w[1] = np.eye(3)
    c = p.replace_arrays(gains=w)
    q = p.targets[0] + np.array([0.0, 0.01, 0.0])
    np.testing.assert_allclose(c.command(0.0, q, np.zeros(3)), [-10.0, 0.0, 0.0], atol=1e-9)


# --- the search vectors ---------------------------------------------------------------------------
def test_standard_vectors_and_views() -> None:
    p = imitation_program(WORLD)
    assert p.n_controllers == 2
    assert p.timing_vector().shape == (2,)
    x = p.pd_vector()
    assert x.shape == (24,)
    np.testing.assert_allclose(p.via_points, [WORLD.program.via_point])
    np.testing.assert_allclose(p.goal, WORLD.task.goal)
    np.testing.assert_array_equal(p.gains, np.tile(np.eye(3), (2, 1, 1)))
    # layout: theta*_1, theta*_2, W1 (row-major), W2
    np.testing.assert_allclose(x[0:3], np.radians([-150, -120, -90]))
    np.testing.assert_allclose(x[3:6], [-math.pi, 0, 0])
    np.testing.assert_array_equal(x[6:15], np.eye(3).ravel())
    np.testing.assert_array_equal(x[15:24], np.eye(3).ravel())
    y = x + np.arange(24) * 1e-3
    q = p.with_pd(y)
    np.testing.assert_array_equal(q.pd_vector(), y)
    np.testing.assert_array_equal(q.gains[0, 1, 2], y[6 + 5])
    np.testing.assert_array_equal(q.via_points[0], y[0:3])
    np.testing.assert_array_equal(q.switch_times, p.switch_times)
    r = p.with_timing(np.array([0.3, 0.8]))
    np.testing.assert_array_equal(r.switch_times, [0.3, 0.8])
    np.testing.assert_array_equal(r.pd_vector(), x)
    # arrays are read-only copies
    with pytest.raises(ValueError):
        p.targets[0, 0] = 1.0


def test_n_via_points() -> None:
    vias = np.radians([[30, 20, 10], [-150, -120, -90]])
    p = MotorProgram.initial(WORLD, [0.2, 0.6, 1.2], vias)
    assert p.n_controllers == 3
    assert p.pd_vector().shape == (36,)
    assert p.timing_vector().shape == (3,)
    lo, hi = p.bounds("pd")
    assert lo.shape == hi.shape == (36,)
    lo, hi = p.bounds("timing")
    assert lo.shape == (3,)
    with pytest.raises(ValueError, match="pd vector: expected 36 values, got 24"):
        p.with_pd(np.zeros(24))


def test_validation_names_the_field() -> None:
    p = MotorProgram.initial(WORLD, [0.5, 1.0])
    with pytest.raises(ValueError, match=r"gains: 25\.0? is outside the allowed range \[-20, 20\]"):
        p.replace_arrays(gains=np.full((2, 3, 3), 25.0))
    with pytest.raises(ValueError, match="switch_times: every value must be finite"):
        p.with_timing(np.array([0.5, np.nan]))
    with pytest.raises(ValueError, match="switch_times"):
        p.with_timing(np.array([-0.1, 1.0]))
    with pytest.raises(ValueError, match="targets"):
        p.replace_arrays(targets=np.zeros((3, 3)))
    assert GAIN_RANGE == (-20.0, 20.0)


# --- policy files -------------------------------------------------------------------------------
def test_json_round_trip(tmp_path: Path) -> None:
    p = imitation_program(WORLD).with_pd(imitation_program(WORLD).pd_vector() * 1.01)
    f = tmp_path / "policy.json"
    f.write_text(json.dumps(p.to_json()))
    q = MotorProgram.load(f)
    for name in ("targets", "gains", "switch_times", "final_target"):
        np.testing.assert_array_equal(getattr(q, name), getattr(p, name))
    assert (q.kp, q.kv, q.torque_limit) == (p.kp, p.kv, p.torque_limit)


def _good() -> dict[str, object]:
    return MotorProgram.initial(WORLD, [0.5, 1.0]).to_json()


@pytest.mark.parametrize(("field", "value", "message"), [
    ("gains", [[1, 0, 0]] * 5, r"gains: expected 18 values \(2 3x3 matrices\), got 15"),
    ("switch_times", [0.5], "switch_times: expected 2 values, got 1"),
    ("goal", [0, 0], "goal: expected 3 values, got 2"),
    ("via_points", [1, 2], "via_points: expected a multiple of 3 values, got 2"),
    ("switch_times", [0.5, float("inf")], "switch_times: every value must be finite"),
    ("goal", [float("nan"), 0, 0], "goal: every value must be finite"),
    ("gains", "identity", "gains: expected numbers"),
    ("kp", "1000", "kp: expected a finite number"),
    ("kv", float("nan"), "kv: expected a finite number"),
    ("torque_limit", -1.0, r"torque_limit: -1(\.0)? is outside the allowed range"),
])
def test_from_json_errors_name_the_field(field: str, value: object, message: str) -> None:
    d = _good()
    d[field] = value
    with pytest.raises(ValueError, match=message):
        MotorProgram.from_json(d)


def test_from_json_missing_field() -> None:
    d = _good()
    del d["switch_times"]
    with pytest.raises(ValueError, match="switch_times: missing"):
        MotorProgram.from_json(d)


def test_load_not_json(tmp_path: Path) -> None:
    f = tmp_path / "p.json"
    f.write_text("{not json")
    with pytest.raises(ValueError, match="not JSON"):
        MotorProgram.load(f)
    f.write_text("[1, 2, 3]")
    with pytest.raises(ValueError, match="expected a JSON object"):
        MotorProgram.load(f)


# --- coupling (Eq. 2-3) -------------------------------------------------------------------------
def test_coupling_hand_examples() -> None:
    eye = np.eye(3)
    assert coupling(np.array([eye, eye])) == 0.0
    # D(ones) = 3/9: C = 2 - (1/3 + 1) = 2/3
    assert coupling(np.array([np.ones((3, 3)), eye])) == pytest.approx(2 / 3)
    # signs do not matter; D([[2,-1,0],[0,-1,0],[0,0,1]]) = 4/5, D(diag) = 1
    w = np.array([[2.0, -1.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]])
    assert coupling(np.array([w, -eye])) == pytest.approx(2 - (0.8 + 1.0))
    # half the mass on the diagonal of both: C = 1 (the paper's level after learning)
    half = np.array([[1.0, 1.0, 0.0], [0.0, 1.0, -1.0], [0.5, 0.5, 1.0]])
    assert coupling(np.array([half, half])) == pytest.approx(1.0)
    # no diagonal at all: C = 2, the maximum
    off = np.ones((3, 3)) - eye
    assert coupling(np.array([off, off])) == pytest.approx(2.0)
    # a zero matrix counts as uncoupled (D = 1), rather than dividing by zero
    assert coupling(np.array([np.zeros((3, 3)), eye])) == 0.0


# --- the imitation trial ------------------------------------------------------------------------
def test_imitation_trial() -> None:
    im = imitate(WORLD, record=True)
    r = im.trial.result
    assert im.complete and r.outcome == "goal"
    t1, t2 = im.switch_times
    assert 0.0 < t1 < t2 <= r.duration
    traj = im.trial.trajectory
    assert traj is not None
    th = WORLD.program.convergence_threshold
    via = np.array(WORLD.program.via_point)
    k1 = round(t1 / WORLD.arm.dt)
    # t1* is the first sample whose largest position error to the via point is below threshold
    err = np.max(np.abs(traj.q - via), axis=1)
    assert err[k1] < th and np.all(err[:k1] >= th)
    k2 = round(t2 / WORLD.arm.dt)
    err2 = np.max(np.abs(traj.q - np.array(WORLD.task.goal)), axis=1)
    assert err2[k2] < th and np.all(err2[k1:k2] >= th)
    p = imitation_program(WORLD)
    np.testing.assert_array_equal(p.switch_times, im.switch_times)


def test_imitation_policy_switches_once_per_stage() -> None:
    pol = ImitationPolicy.for_world(WORLD)
    out = np.empty(3)
    via = np.array(WORLD.program.via_point)
    pol.command(0.0, np.zeros(3), np.zeros(3), out)
    assert pol.switch_times == []
    np.testing.assert_allclose(out, np.clip(KP * via, -50, 50))
    pol.command(1.0, via, np.zeros(3), out)
    assert pol.switch_times == [1.0]
    pol.command(1.001, via, np.zeros(3), out)
    assert pol.switch_times == [1.0]
    np.testing.assert_allclose(out, np.clip(KP * (np.array(WORLD.task.goal) - via), -50, 50))


def test_imitation_with_a_threshold_tighter_than_the_goal() -> None:
    """With a 1 deg threshold the goal region (5 deg, 0.5 rad/s) ends the trial before PD2's error
    falls below it: the goal entry counts as PD2's convergence, so t2* is the trial's end."""
    from dataclasses import replace

    w = replace(WORLD, program=replace(WORLD.program, convergence_threshold=math.radians(1.0)))
    im = imitate(w)
    assert im.complete and im.trial.result.outcome == "goal"
    assert len(im.switch_times) == 2
    assert im.switch_times[1] == pytest.approx(im.trial.result.duration)
    assert imitation_program(w).switch_times[1] == pytest.approx(im.trial.result.duration)
