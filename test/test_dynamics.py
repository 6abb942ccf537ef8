"""The arm's forward dynamics against two independent rigid-body libraries, energy conservation,
and the inverse-dynamics round trip.

Both references are built here from SPEC §1 alone: three revolute joints about z (x right, y up,
gravity along -y), each link hanging along its local -y axis at zero angle, so that a link at
absolute angle phi points along (sin phi, -cos phi) and the joint angles map one to one (q1
absolute, q2 and q3 relative - exactly what a serial chain's joint coordinates are).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from weightlift_ros.model.world import World
from weightlift_ros.sim.dynamics import energy, euler_step, forward_dynamics, inverse_dynamics, step_inplace

ARM = World.load().arm
L = 1.0      # SPEC §1: every link 1 m, 1 kg, a uniform slender rod
M = 1.0
G = 9.81


def random_cases(n: int, seed: int) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, float]]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        q = rng.uniform(-math.pi, math.pi, 3)
        qd = rng.uniform(-8.0, 8.0, 3)
        tau = rng.uniform(-50.0, 50.0, 3)
        payload = float(rng.choice([0.0, rng.uniform(0.0, 10.0)]))
        out.append((q, qd, tau, payload))
    return out


CASES = random_cases(40, seed=20240601)


def test_config_is_the_spec_arm() -> None:
    # the references below hard-code SPEC §1; they only test forward_dynamics if config agrees
    assert ARM.link_lengths == (L, L, L)
    assert ARM.link_masses == (M, M, M)
    assert ARM.gravity == G


# --- Pinocchio --------------------------------------------------------------------------------
def pinocchio_model(payload: float):  # type: ignore[no-untyped-def]
    import pinocchio as pin

    model = pin.Model()
    model.gravity.linear = np.array([0.0, -G, 0.0])
    rod = np.diag([M * L * L / 12.0, 0.0, M * L * L / 12.0])     # slender rod along y
    parent = 0
    for i in range(3):
        placement = pin.SE3(np.eye(3), np.array([0.0, -L if i > 0 else 0.0, 0.0]))
        parent = model.addJoint(parent, pin.JointModelRZ(), placement, f"joint{i + 1}")
        inertia = pin.Inertia(M, np.array([0.0, -L / 2, 0.0]), rod)
        if i == 2:
            inertia = inertia + pin.Inertia(payload, np.array([0.0, -L, 0.0]), np.zeros((3, 3)))
        model.appendBodyToJoint(parent, inertia, pin.SE3.Identity())
    return model


@pytest.mark.parametrize("case", range(len(CASES)))
def test_forward_dynamics_matches_pinocchio(case: int) -> None:
    import pinocchio as pin

    q, qd, tau, payload = CASES[case]
    model = pinocchio_model(payload)
    data = model.createData()
    ref = pin.aba(model, data, q, qd, tau)
    ours = forward_dynamics(q, qd, tau, payload)
    np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-9)
    # and the same torques back (RNEA both sides)
    np.testing.assert_allclose(inverse_dynamics(q, qd, ours, payload),
                               pin.rnea(model, data, q, qd, ours), rtol=0, atol=1e-9)


# --- MuJoCo -----------------------------------------------------------------------------------
def mujoco_xml(payload: float) -> str:
    # MuJoCo wants strictly positive principal inertias; the rod's moment about its own axis (y)
    # never enters planar motion about z, so a negligible value there changes nothing.
    rod = f'mass="{M}" pos="0 {-L / 2} 0" diaginertia="{M * L * L / 12.0} 1e-12 {M * L * L / 12.0}"'
    tip = (f'<body name="payload" pos="0 {-L} 0"><inertial mass="{payload}" pos="0 0 0" '
           f'diaginertia="1e-12 1e-12 1e-12"/></body>') if payload > 0 else ""
    body = ""
    for i in range(3, 0, -1):
        pos = "0 0 0" if i == 1 else f"0 {-L} 0"
        inner = body if i < 3 else tip
        body = (f'<body name="link{i}" pos="{pos}"><joint name="j{i}" type="hinge" axis="0 0 1" '
                f'damping="0" armature="0" frictionloss="0"/><inertial {rod}/>{inner}</body>')
    return (f'<mujoco><compiler angle="radian" inertiafromgeom="false"/>'
            f'<option gravity="0 {-G} 0" timestep="0.001"><flag contact="disable"/></option>'
            f'<worldbody>{body}</worldbody></mujoco>')


@pytest.mark.parametrize("case", range(len(CASES)))
def test_forward_dynamics_matches_mujoco(case: int) -> None:
    import mujoco

    q, qd, tau, payload = CASES[case]
    model = mujoco.MjModel.from_xml_string(mujoco_xml(payload))
    data = mujoco.MjData(model)
    data.qpos[:] = q
    data.qvel[:] = qd
    data.qfrc_applied[:] = tau
    mujoco.mj_forward(model, data)
    # the 1e-12 inertias above move the answer by ~1e-12 at most
    np.testing.assert_allclose(forward_dynamics(q, qd, tau, payload), data.qacc, rtol=0, atol=1e-9)


def test_mujoco_reference_is_sensitive() -> None:
    """The comparison above could not pass with a wrong payload or a sign error: a guard against a
    reference that agrees with anything."""
    import mujoco

    q, qd, tau, payload = CASES[1]
    model = mujoco.MjModel.from_xml_string(mujoco_xml(payload + 0.1))
    data = mujoco.MjData(model)
    data.qpos[:] = q
    data.qvel[:] = qd
    data.qfrc_applied[:] = tau
    mujoco.mj_forward(model, data)
    assert np.max(np.abs(forward_dynamics(q, qd, tau, payload) - data.qacc)) > 1e-4
    assert np.max(np.abs(forward_dynamics(q, qd, -tau, payload) - data.qacc)) > 1e-4


# --- hand-checkable special cases ---------------------------------------------------------------
def test_hanging_at_rest_is_an_equilibrium() -> None:
    np.testing.assert_allclose(forward_dynamics(np.zeros(3), np.zeros(3), np.zeros(3), 2.0),
                               np.zeros(3), atol=1e-12)


def test_horizontal_static_torques() -> None:
    # arm straight out to the right (q1 = +90 deg): gravity moments about each joint
    q = np.array([math.pi / 2, 0.0, 0.0])
    m = 0.5
    expect = G * np.array([M * (0.5 + 1.5 + 2.5) + m * 3.0, M * (0.5 + 1.5) + m * 2.0,
                           M * 0.5 + m * 1.0])
    np.testing.assert_allclose(inverse_dynamics(q, np.zeros(3), np.zeros(3), m), expect, atol=1e-12)


# --- inverse dynamics ----------------------------------------------------------------------------
@pytest.mark.parametrize("case", range(0, len(CASES), 4))
def test_inverse_dynamics_round_trip(case: int) -> None:
    q, qd, tau, payload = CASES[case]
    qdd = forward_dynamics(q, qd, tau, payload)
    np.testing.assert_allclose(inverse_dynamics(q, qd, qdd, payload), tau, rtol=0, atol=1e-9)
    qdd2 = np.random.default_rng(case).normal(0.0, 20.0, 3)
    tau2 = inverse_dynamics(q, qd, qdd2, payload)
    np.testing.assert_allclose(forward_dynamics(q, qd, tau2, payload), qdd2, rtol=0, atol=1e-9)


def test_bad_shapes_are_refused() -> None:
    with pytest.raises(ValueError, match="q: expected shape"):
        forward_dynamics(np.zeros(2), np.zeros(3), np.zeros(3), 0.0)
    with pytest.raises(ValueError, match="tau: expected shape"):
        forward_dynamics(np.zeros(3), np.zeros(3), np.zeros(4), 0.0)


# --- energy ------------------------------------------------------------------------------------
def _rk4(q: np.ndarray, qd: np.ndarray, payload: float, dt: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    zero = np.zeros(3)

    def f(x: np.ndarray) -> np.ndarray:
        return np.concatenate([x[3:], forward_dynamics(x[:3], x[3:], zero, payload)])

    x = np.concatenate([q, qd])
    for _ in range(n):
        k1 = f(x)
        k2 = f(x + 0.5 * dt * k1)
        k3 = f(x + 0.5 * dt * k2)
        k4 = f(x + dt * k3)
        x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x[:3], x[3:]


def test_energy_function_is_independent_of_dynamics() -> None:
    # energy() is the check's yardstick: pin it by hand (arm horizontal, at rest; and hanging,
    # spinning rigidly at w: KE = 1/2 I w^2 with I of three rods plus the payload about the shoulder)
    m, w = 0.7, 1.3
    assert energy(np.array([math.pi / 2, 0, 0]), np.zeros(3), m) == pytest.approx(0.0, abs=1e-12)
    inertia = M * L * L * (1 / 3 + (1 / 12 + 1.5**2) + (1 / 12 + 2.5**2)) + m * 9.0
    pe = -G * (M * (0.5 + 1.5 + 2.5) + 3.0 * m)
    assert energy(np.zeros(3), np.array([w, 0, 0]), m) == pytest.approx(0.5 * inertia * w * w + pe,
                                                                         rel=1e-12)


@pytest.mark.parametrize("payload", [0.0, 1.5])
def test_energy_conserved_rk4(payload: float) -> None:
    """Zero torque, RK4 on forward_dynamics at dt = 0.5 ms for 2 s of vigorous swinging: the
    total energy (tens of joules) stays within 1e-6 J (RK4's own error here is ~3e-7 J)."""
    q0 = np.array([2.0, -1.0, 0.7])
    qd0 = np.array([1.5, -2.0, 3.0])
    e0 = energy(q0, qd0, payload)
    q, qd = _rk4(q0, qd0, payload, 5e-4, 4000)
    assert abs(energy(q, qd, payload) - e0) < 1e-6
    assert np.max(np.abs(q - q0)) > 0.5       # it really moved


def _energy_drift(integrator: str, dt_ns: int, seconds: float = 1.0) -> float:
    arm = replace(ARM, integrator=integrator, dt_ns=dt_ns)
    model = arm.packed()
    q = np.array([2.0, -1.0, 0.7])
    qd = np.array([1.5, -2.0, 3.0])
    e0 = energy(q, qd, 0.5)
    worst = 0.0
    for k in range(round(seconds / arm.dt)):
        step_inplace(model, arm.integrator_code, arm.dt, q, qd, np.zeros(3), 0.5)
        if k % 100 == 0:
            worst = max(worst, abs(energy(q, qd, 0.5) - e0))
    return worst


@pytest.mark.parametrize("integrator", ["semi_implicit", "explicit"])
def test_energy_first_order_in_dt(integrator: str) -> None:
    """The package's own step function with zero torque, 1 s of a ~11 J swing: at dt = 10 us the
    energy stays within 1e-2 J (measured: 4.9e-3 semi-implicit, 3.5e-3 explicit), and halving the
    step halves the error - both Euler variants converge to conservation at first order."""
    fine = _energy_drift(integrator, 10_000)
    coarse = _energy_drift(integrator, 20_000)
    assert fine < 1e-2
    assert 1.8 < coarse / fine < 2.2


def test_explicit_euler_gains_energy() -> None:
    """Explicit Euler (the default) pumps energy into an undamped pendulum - the known cost of
    the variant, a few tenths of a joule per second here at dt = 1 ms."""
    q, qd = np.array([1.0, 0.0, 0.0]), np.zeros(3)
    e0 = energy(q, qd, 0.0)
    arm = replace(ARM, integrator="explicit")
    for _ in range(1000):
        q, qd = euler_step(q, qd, np.zeros(3), 0.0, arm)
    gain = energy(q, qd, 0.0) - e0
    assert 0.0 < gain < 1.0


def test_euler_variants_differ_as_stated() -> None:
    q, qd, tau = np.array([0.3, 0.2, -0.1]), np.array([1.0, -1.0, 0.5]), np.array([5.0, 0.0, -3.0])
    a = forward_dynamics(q, qd, tau, 0.2)
    dt = ARM.dt
    qe, qde = euler_step(q, qd, tau, 0.2, replace(ARM, integrator="explicit"))
    np.testing.assert_allclose(qe, q + dt * qd, atol=1e-15)
    np.testing.assert_allclose(qde, qd + dt * a, atol=1e-15)
    qs, qds = euler_step(q, qd, tau, 0.2, replace(ARM, integrator="semi_implicit"))
    np.testing.assert_allclose(qds, qd + dt * a, atol=1e-15)
    np.testing.assert_allclose(qs, q + dt * (qd + dt * a), atol=1e-15)


def test_other_arm_parameters_are_used() -> None:
    # a heavier first link must change the answer (the packed model is really read)
    heavy = replace(ARM, link_masses=(2.0, 1.0, 1.0))
    q, qd, tau = np.array([0.5, 0.1, 0.2]), np.zeros(3), np.zeros(3)
    assert not np.allclose(forward_dynamics(q, qd, tau, 0.0, heavy), forward_dynamics(q, qd, tau, 0.0))
