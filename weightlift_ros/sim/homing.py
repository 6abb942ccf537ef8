"""The homing move: how a driver adapter brings a bare arm back to the task's start posture and
holds it there (docs/interfaces.md, "A bare arm and its adapter"). Plain numpy, no ROS: the
adapter node runs it per sample, ``bench/bare_arm_homing.py`` and the tests in-process.

The law is a PD in joint acceleration through the arm's own dynamics (computed torque, for the
mounted payload), its speed bounded, its torque within the arm's limit (:func:`homing_torque`).
Each joint then follows the same critically damped error dynamics, whatever the posture and
payload, as long as no torque saturates. Why not a plain joint PD (tau = kp e - kv qd, the first
law here): its damping acts through the inverse mass matrix, whose largest eigenvalue is large
when the arm is folded, and with the command one step late (a realtime arm) it diverged from
every posture tried; this law homes at every lag measured (0-30 steps,
``bench/bare_arm_homing.py --delays``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from weightlift_ros.model.units import FloatArray
from weightlift_ros.model.world import P_G, ArmModel
from weightlift_ros.sim.dynamics import _bias, _mass_matrix
from weightlift_ros.sim.geometry import link_sincos

HOMED = "homed"


def homing_torque(model: FloatArray, start: FloatArray, q: FloatArray, qd: FloatArray,
                  omega: float, zeta: float, v_max: float, payload: float, limit: float,
                  out: FloatArray) -> None:
    """The homing law's torque for the sample (q, qd), within +-``limit``, into ``out``.

    Desired joint accelerations a = d (v_des - qd), v_des = (k / d)(start - q) bounded by
    ``v_max`` (k = omega^2, d = 2 zeta omega): a = k e - d qd near the start, a move at v_max at
    most far from it. tau = M(q) a + h(q, qd). A joint whose torque would exceed the limit is held
    at the limit and its acceleration left to the dynamics, one joint at a time, the worst first;
    the others' torques are then recomputed for the accelerations they still ask for (the rows of
    M a + h = tau solved for the held joints' accelerations). Clipping every joint at once instead
    lets a heavy arm at the top fold and wind its elbow (bench/bare_arm_homing.py --tolerances:
    8 of 100 trial ends did not home at >= 1 kg; this way 1, see docs/interfaces.md)."""
    k, d = omega * omega, 2.0 * zeta * omega
    a = d * (np.clip((k / d) * (start - q), -v_max, v_max) - qd)
    s1, c1, s2, c2, s3, c3 = link_sincos(q)
    w1 = float(qd[0])
    w2 = w1 + float(qd[1])
    w3 = w2 + float(qd[2])
    h = np.array(_bias(model, s1, c1, s2, c2, s3, c3, w1, w2, w3, model[P_G], payload))
    m11, m21, m31, m22, m32, m33 = _mass_matrix(model, s1, c1, s2, c2, s3, c3, payload)
    m = np.array([[m11, m21, m31], [m21, m22, m32], [m31, m32, m33]])
    tau = m @ a + h
    held = np.zeros(3, dtype=bool)
    for _ in range(3):
        over = np.where(held, 0.0, np.abs(tau) - limit)
        j = int(np.argmax(over))
        if over[j] <= 0.0:
            break
        held[j] = True
        free = ~held
        t_held = np.clip(tau[held], -limit, limit)
        a[held] = np.linalg.solve(m[np.ix_(held, held)],
                                  t_held - h[held] - m[np.ix_(held, free)] @ a[free])
        tau = m @ a + h
        tau[held] = t_held
    np.clip(tau, -limit, limit, out=out)


@dataclass(frozen=True)
class HomingSpec:
    """The homing move's gains, tolerances and bounds (config/nodes.yaml, driver_adapter)."""

    frequency: float            # rad/s, omega of the error dynamics
    damping: float              # zeta (1: critically damped)
    speed: float                # rad/s, the largest joint speed the move asks for
    position_tolerance: float   # rad, every |q_j - start_j|
    velocity_tolerance: float   # rad/s, every |qd_j|
    hold_ns: int                # arm time inside both tolerances before the move is done
    timeout_ns: int             # arm time before the move fails


class HomingMove:
    """One homing move, fed the arm's samples in order: :meth:`answer` gives for each sample the
    torque to command, or None once the move has ended - then :attr:`homed_at` is the stamp of
    the sample it ended on (the next trial's t0), or :attr:`why` says why it failed."""

    def __init__(self, arm: ArmModel, start: tuple[float, float, float], payload: float,
                 spec: HomingSpec) -> None:
        self._model = arm.packed()
        self._limit = arm.torque_limit
        self._start = np.array(start, dtype=np.float64)
        self.payload = float(payload)
        self.spec = spec
        self.tau = np.zeros(3)
        self.first: int | None = None       # stamp of the first sample
        self.inside_since: int | None = None
        self.homed_at: int | None = None
        self.why = ""
        self.answered = 0

    @property
    def ended(self) -> bool:
        return self.homed_at is not None or bool(self.why)

    def answer(self, stamp: int, q: FloatArray, qd: FloatArray) -> FloatArray | None:
        if self.ended:
            return None
        s = self.spec
        if self.first is None:
            self.first = stamp
        err = float(np.max(np.abs(self._start - q)))
        speed = float(np.max(np.abs(qd)))
        if err <= s.position_tolerance and speed <= s.velocity_tolerance:
            if self.inside_since is None:
                self.inside_since = stamp
            if stamp - self.inside_since >= s.hold_ns:
                self.homed_at = stamp
                return None
        else:
            self.inside_since = None
        if stamp - self.first >= s.timeout_ns:
            self.why = (f"homing did not hold the start posture within {s.timeout_ns * 1e-9:g} s "
                        f"of arm time: largest joint error {err:.3g} rad, largest speed "
                        f"{speed:.3g} rad/s (tolerances {s.position_tolerance:g} rad, "
                        f"{s.velocity_tolerance:g} rad/s)")
            return None
        homing_torque(self._model, self._start, q, qd, s.frequency, s.damping, s.speed,
                      self.payload, self._limit, self.tau)
        self.answered += 1
        return self.tau
