"""Forward dynamics of the planar three-link arm by the recursive Newton-Euler method.

Walker & Orin's method 1: the bias torques are one RNEA pass with the actual velocities and zero
acceleration; column j of the 3x3 mass matrix is an RNEA pass with zero velocity, no gravity and a
unit acceleration of joint j. The mass matrix is then solved by an unrolled Cholesky factorisation.

Conventions (SPEC §1): q1 is the absolute angle of link 1 from straight down, q2 and q3 are
relative; a link at absolute angle phi points along (sin phi, -cos phi); gravity is along -y.
Integration is Euler's method in the variant named by ``arm.integrator`` (``explicit`` by default):
one function, :func:`step_inplace`, does it for every caller.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from weightlift_ros.jit import leaf
from weightlift_ros.model.units import FloatArray
from weightlift_ros.model.world import P_G, P_L1, P_L2, P_L3, P_M1, P_M2, P_M3, ArmModel
from weightlift_ros.sim.geometry import link_sincos


@leaf
def _rnea(model: FloatArray, s1: float, c1: float, s2: float, c2: float, s3: float, c3: float,
          w1: float, w2: float, w3: float, a1: float, a2: float, a3: float,
          gy: float, payload: float) -> tuple[float, float, float]:
    """Joint torques for absolute link angular velocities w and accelerations a.

    (s_i, c_i) are sin and cos of link i's absolute angle; the base is accelerated by gy along +y
    (gravity by d'Alembert: gy = g with gravity, 0 without).
    """
    l1 = model[P_L1]
    l2 = model[P_L2]
    l3 = model[P_L3]
    m1 = model[P_M1]
    m2 = model[P_M2]
    m3 = model[P_M3]
    # unit vector u = (s, -c) along the link, its left normal n = (c, s)
    # forward: linear acceleration of each joint and of each centre of mass
    ax = 0.0
    ay = gy
    h1 = 0.5 * l1
    acx1 = ax + a1 * h1 * c1 - w1 * w1 * h1 * s1
    acy1 = ay + a1 * h1 * s1 + w1 * w1 * h1 * c1
    ax = ax + a1 * l1 * c1 - w1 * w1 * l1 * s1
    ay = ay + a1 * l1 * s1 + w1 * w1 * l1 * c1
    h2 = 0.5 * l2
    acx2 = ax + a2 * h2 * c2 - w2 * w2 * h2 * s2
    acy2 = ay + a2 * h2 * s2 + w2 * w2 * h2 * c2
    ax = ax + a2 * l2 * c2 - w2 * w2 * l2 * s2
    ay = ay + a2 * l2 * s2 + w2 * w2 * l2 * c2
    h3 = 0.5 * l3
    acx3 = ax + a3 * h3 * c3 - w3 * w3 * h3 * s3
    acy3 = ay + a3 * h3 * s3 + w3 * w3 * h3 * c3
    ax = ax + a3 * l3 * c3 - w3 * w3 * l3 * s3
    ay = ay + a3 * l3 * s3 + w3 * w3 * l3 * c3
    # backward: force f_i exerted on link i at its proximal joint, moment n_i about that joint
    fx = payload * ax
    fy = payload * ay
    # link 3
    gx3 = m3 * acx3
    gy3 = m3 * acy3
    n3 = (m3 * l3 * l3 / 12.0) * a3 + h3 * (s3 * gy3 + c3 * gx3) + l3 * (s3 * fy + c3 * fx)
    fx = fx + gx3
    fy = fy + gy3
    # link 2
    gx2 = m2 * acx2
    gy2 = m2 * acy2
    n2 = (m2 * l2 * l2 / 12.0) * a2 + h2 * (s2 * gy2 + c2 * gx2) + l2 * (s2 * fy + c2 * fx) + n3
    fx = fx + gx2
    fy = fy + gy2
    # link 1
    gx1 = m1 * acx1
    gy1 = m1 * acy1
    n1 = (m1 * l1 * l1 / 12.0) * a1 + h1 * (s1 * gy1 + c1 * gx1) + l1 * (s1 * fy + c1 * fx) + n2
    return n1, n2, n3


@leaf
def bias_torques(model: FloatArray, s1: float, c1: float, s2: float, c2: float, s3: float, c3: float,
          w1: float, w2: float, w3: float, gy: float, payload: float) -> tuple[float, float, float]:
    """Walker & Orin's bias pass: :func:`_rnea` with zero accelerations, written out without the
    terms that are then exactly zero. Every remaining operation is _rnea's, in _rnea's order, so
    the result is bit for bit the same (test_kernel pins it) at a third of the work."""
    l1 = model[P_L1]
    l2 = model[P_L2]
    l3 = model[P_L3]
    m1 = model[P_M1]
    m2 = model[P_M2]
    m3 = model[P_M3]
    ax = 0.0
    ay = gy
    h1 = 0.5 * l1
    acx1 = ax - w1 * w1 * h1 * s1
    acy1 = ay + w1 * w1 * h1 * c1
    ax = ax - w1 * w1 * l1 * s1
    ay = ay + w1 * w1 * l1 * c1
    h2 = 0.5 * l2
    acx2 = ax - w2 * w2 * h2 * s2
    acy2 = ay + w2 * w2 * h2 * c2
    ax = ax - w2 * w2 * l2 * s2
    ay = ay + w2 * w2 * l2 * c2
    h3 = 0.5 * l3
    acx3 = ax - w3 * w3 * h3 * s3
    acy3 = ay + w3 * w3 * h3 * c3
    ax = ax - w3 * w3 * l3 * s3
    ay = ay + w3 * w3 * l3 * c3
    fx = payload * ax
    fy = payload * ay
    gx3 = m3 * acx3
    gy3 = m3 * acy3
    n3 = h3 * (s3 * gy3 + c3 * gx3) + l3 * (s3 * fy + c3 * fx)
    fx = fx + gx3
    fy = fy + gy3
    gx2 = m2 * acx2
    gy2 = m2 * acy2
    n2 = h2 * (s2 * gy2 + c2 * gx2) + l2 * (s2 * fy + c2 * fx) + n3
    fx = fx + gx2
    fy = fy + gy2
    gx1 = m1 * acx1
    gy1 = m1 * acy1
    n1 = h1 * (s1 * gy1 + c1 * gx1) + l1 * (s1 * fy + c1 * fx) + n2
    return n1, n2, n3


@leaf
def mass_matrix(model: FloatArray, s1: float, c1: float, s2: float, c2: float, s3: float,
                 c3: float, payload: float) -> tuple[float, float, float, float, float, float]:
    """The lower triangle (m11, m21, m31, m22, m32, m33) of the mass matrix: Walker & Orin's unit
    acceleration passes of :func:`_rnea` (zero velocity, no gravity, joint j accelerated), written
    out without the exactly-zero terms and without the upper-triangle outputs nobody reads.
    Same operations in the same order as _rnea, hence bit for bit the same numbers."""
    l1 = model[P_L1]
    l2 = model[P_L2]
    l3 = model[P_L3]
    m1 = model[P_M1]
    m2 = model[P_M2]
    m3 = model[P_M3]
    h1 = 0.5 * l1
    h2 = 0.5 * l2
    h3 = 0.5 * l3
    i1 = m1 * l1 * l1 / 12.0
    i2 = m2 * l2 * l2 / 12.0
    i3 = m3 * l3 * l3 / 12.0
    # column 1: every link accelerated
    acx1 = h1 * c1
    acy1 = h1 * s1
    ax = l1 * c1
    ay = l1 * s1
    acx2 = ax + h2 * c2
    acy2 = ay + h2 * s2
    ax = ax + l2 * c2
    ay = ay + l2 * s2
    acx3 = ax + h3 * c3
    acy3 = ay + h3 * s3
    ax = ax + l3 * c3
    ay = ay + l3 * s3
    fx = payload * ax
    fy = payload * ay
    gx3 = m3 * acx3
    gy3 = m3 * acy3
    m31 = i3 + h3 * (s3 * gy3 + c3 * gx3) + l3 * (s3 * fy + c3 * fx)
    fx = fx + gx3
    fy = fy + gy3
    gx2 = m2 * acx2
    gy2 = m2 * acy2
    m21 = i2 + h2 * (s2 * gy2 + c2 * gx2) + l2 * (s2 * fy + c2 * fx) + m31
    fx = fx + gx2
    fy = fy + gy2
    gx1 = m1 * acx1
    gy1 = m1 * acy1
    m11 = i1 + h1 * (s1 * gy1 + c1 * gx1) + l1 * (s1 * fy + c1 * fx) + m21
    # column 2: links 2 and 3 accelerated
    acx2 = h2 * c2
    acy2 = h2 * s2
    ax = l2 * c2
    ay = l2 * s2
    acx3 = ax + h3 * c3
    acy3 = ay + h3 * s3
    ax = ax + l3 * c3
    ay = ay + l3 * s3
    fx = payload * ax
    fy = payload * ay
    gx3 = m3 * acx3
    gy3 = m3 * acy3
    m32 = i3 + h3 * (s3 * gy3 + c3 * gx3) + l3 * (s3 * fy + c3 * fx)
    fx = fx + gx3
    fy = fy + gy3
    gx2 = m2 * acx2
    gy2 = m2 * acy2
    m22 = i2 + h2 * (s2 * gy2 + c2 * gx2) + l2 * (s2 * fy + c2 * fx) + m32
    # column 3: link 3 accelerated
    gx3 = m3 * (h3 * c3)
    gy3 = m3 * (h3 * s3)
    fx = payload * (l3 * c3)
    fy = payload * (l3 * s3)
    m33 = i3 + h3 * (s3 * gy3 + c3 * gx3) + l3 * (s3 * fy + c3 * fx)
    return m11, m21, m31, m22, m32, m33


@leaf
def accelerations_sc(model: FloatArray, s1: float, c1: float, s2: float, c2: float, s3: float,
                     c3: float, qd: FloatArray, tau: FloatArray,
                     payload: float) -> tuple[float, float, float]:
    """:func:`accelerations` for a configuration given by
    :func:`weightlift_ros.sim.geometry.link_sincos` (the compiled trial shares those with the
    contact test)."""
    w1 = qd[0]
    w2 = w1 + qd[1]
    w3 = w2 + qd[2]
    b1, b2, b3 = bias_torques(model, s1, c1, s2, c2, s3, c3, w1, w2, w3, model[P_G], payload)
    m11, m21, m31, m22, m32, m33 = mass_matrix(model, s1, c1, s2, c2, s3, c3, payload)
    r1 = tau[0] - b1
    r2 = tau[1] - b2
    r3 = tau[2] - b3
    # Cholesky M = L L^T of the symmetric positive definite mass matrix (lower triangle used)
    l11 = math.sqrt(m11)
    l21 = m21 / l11
    l31 = m31 / l11
    l22 = math.sqrt(m22 - l21 * l21)
    l32 = (m32 - l31 * l21) / l22
    l33 = math.sqrt(m33 - l31 * l31 - l32 * l32)
    y1 = r1 / l11
    y2 = (r2 - l21 * y1) / l22
    y3 = (r3 - l31 * y1 - l32 * y2) / l33
    x3 = y3 / l33
    x2 = (y2 - l32 * x3) / l22
    x1 = (y1 - l21 * x2 - l31 * x3) / l11
    return x1, x2, x3


@leaf
def accelerations(model: FloatArray, q: FloatArray, qd: FloatArray, tau: FloatArray,
                  payload: float) -> tuple[float, float, float]:
    """Joint accelerations qdd = M(q)^-1 (tau - h(q, qd))."""
    s1, c1, s2, c2, s3, c3 = link_sincos(q)
    return accelerations_sc(model, s1, c1, s2, c2, s3, c3, qd, tau, payload)


@leaf
def step_sc(model: FloatArray, integrator: int, dt: float, q: FloatArray, qd: FloatArray,
            tau: FloatArray, payload: float, s1: float, c1: float, s2: float, c2: float,
            s3: float, c3: float) -> None:
    """:func:`step_inplace` with q's :func:`~weightlift_ros.sim.geometry.link_sincos` given."""
    a1, a2, a3 = accelerations_sc(model, s1, c1, s2, c2, s3, c3, qd, tau, payload)
    if integrator == 0:
        q[0] += dt * qd[0]
        q[1] += dt * qd[1]
        q[2] += dt * qd[2]
        qd[0] += dt * a1
        qd[1] += dt * a2
        qd[2] += dt * a3
    else:
        qd[0] += dt * a1
        qd[1] += dt * a2
        qd[2] += dt * a3
        q[0] += dt * qd[0]
        q[1] += dt * qd[1]
        q[2] += dt * qd[2]


@leaf
def step_inplace(model: FloatArray, integrator: int, dt: float, q: FloatArray, qd: FloatArray,
                 tau: FloatArray, payload: float) -> None:
    """One Euler step of length dt; integrator 0 = explicit, 1 = semi-implicit in velocity."""
    s1, c1, s2, c2, s3, c3 = link_sincos(q)
    step_sc(model, integrator, dt, q, qd, tau, payload, s1, c1, s2, c2, s3, c3)


@lru_cache(maxsize=1)
def default_arm() -> ArmModel:
    from weightlift_ros.model.world import World

    return World.load().arm


def _as3(x: object, name: str) -> FloatArray:
    a = np.asarray(x, dtype=np.float64)
    if a.shape != (3,):
        raise ValueError(f"{name}: expected shape (3,), got {a.shape}")
    return a


def forward_dynamics(q: FloatArray, qd: FloatArray, tau: FloatArray, payload: float,
                     arm: ArmModel | None = None) -> FloatArray:
    """Joint accelerations of the arm (SPEC §1) for the applied torques ``tau`` and a payload in
    kg at the tip of link 3. Arrays of shape (3,); the arm defaults to ``config/arm.yaml``."""
    model = (arm or default_arm()).packed()
    a = accelerations(model, _as3(q, "q"), _as3(qd, "qd"), _as3(tau, "tau"), float(payload))
    return np.array(a, dtype=np.float64)


def inverse_dynamics(q: FloatArray, qd: FloatArray, qdd: FloatArray, payload: float,
                     arm: ArmModel | None = None) -> FloatArray:
    """Joint torques that produce ``qdd`` (one RNEA pass)."""
    model = (arm or default_arm()).packed()
    q = _as3(q, "q")
    qd = _as3(qd, "qd")
    qdd = _as3(qdd, "qdd")
    p = np.cumsum(q)
    w = np.cumsum(qd)
    al = np.cumsum(qdd)
    t = _rnea(model, math.sin(p[0]), math.cos(p[0]), math.sin(p[1]), math.cos(p[1]),
              math.sin(p[2]), math.cos(p[2]), w[0], w[1], w[2], al[0], al[1], al[2],
              model[P_G], float(payload))
    return np.array(t, dtype=np.float64)


def euler_step(q: FloatArray, qd: FloatArray, tau: FloatArray, payload: float,
               arm: ArmModel | None = None) -> tuple[FloatArray, FloatArray]:
    """One integration step from (q, qd) under ``tau``; returns new arrays."""
    arm = arm or default_arm()
    q2 = _as3(q, "q").copy()
    qd2 = _as3(qd, "qd").copy()
    step_inplace(arm.packed(), arm.integrator_code, arm.dt, q2, qd2, _as3(tau, "tau"), float(payload))
    return q2, qd2


def energy(q: FloatArray, qd: FloatArray, payload: float, arm: ArmModel | None = None) -> float:
    """Kinetic plus potential energy (J), for conservation checks."""
    arm = arm or default_arm()
    p = np.cumsum(q)
    w = np.cumsum(qd)
    x = y = vx = vy = 0.0
    ke = pe = 0.0
    for i in range(3):
        li, mi = arm.link_lengths[i], arm.link_masses[i]
        s, c = math.sin(p[i]), math.cos(p[i])
        # centre of mass
        cx, cy = x + 0.5 * li * s, y - 0.5 * li * c
        cvx, cvy = vx + 0.5 * li * c * w[i], vy + 0.5 * li * s * w[i]
        ke += 0.5 * mi * (cvx * cvx + cvy * cvy) + 0.5 * (mi * li * li / 12.0) * w[i] ** 2
        pe += mi * arm.gravity * cy
        x, y = x + li * s, y - li * c
        vx, vy = vx + li * c * w[i], vy + li * s * w[i]
        del cx
    ke += 0.5 * payload * (vx * vx + vy * vy)
    pe += payload * arm.gravity * y
    return ke + pe
