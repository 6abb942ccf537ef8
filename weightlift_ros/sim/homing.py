"""The homing move: how a driver adapter brings a bare arm back to the task's start posture and
holds it there (docs/interfaces.md, "A bare arm and its adapter"). Plain numpy, no ROS: the
adapter node runs it per sample, ``bench/bare_arm_homing.py`` and the tests in-process.

The way back is the trial's own (:class:`JointPath`, kept by whoever watches the samples): the
arm reached where it is along a path that touched nothing, so that path reversed touches nothing
either. Planning afresh in the arena's geometry was the other way the issue offered; retracing
needs no search, cannot wander into a region the arm never visited (the arena file may not list
every obstacle a real cell has, and a path the arm took is known free of those too), and the arm's
dynamics along it are known to be feasible at the trial's own speed. A move has three phases:

1. **brake**: stop the arm where it is (computed torque for a = -2 zeta omega qd); a trial that
   ended in a contact has the arm on or in the obstacle now;
2. **retrace** (:func:`plan_retrace`): a short straight move off the contact to the last sample
   of the path that was clear by the margin (all of it, after a clear trial), then the path back
   to the start, shortened wherever a straight joint-space line between two of its points keeps
   the margin too (every line checked along its whole length with :func:`segment_clearance`).
   The arm tracks a reference moving along those lines, rest to rest on each, at most ``speed``
   and ``acceleration``; the reference waits while the arm lags it by more than a quarter of the
   margin (a heavy arm whose torque saturates), so the arm stays within the margin of the
   checked lines;
3. **settle**: the PD law on the start until the arm has held it within the tolerances.

The law in each phase is a PD in joint acceleration through the arm's own dynamics (computed
torque, for the mounted payload), its speed bounded, its torque within the arm's limit
(:func:`homing_torque`). Why not a plain joint PD (tau = kp e - kv qd, the first law here): its
damping acts through the inverse mass matrix, whose largest eigenvalue is large when the arm is
folded, and with the command one step late (a realtime arm) it diverged from every posture tried;
this law homes at every lag measured (0-30 steps, ``bench/bare_arm_homing.py --delays``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from weightlift_ros.jit import njit
from weightlift_ros.model.units import FloatArray
from weightlift_ros.model.world import P_G, Arena, ArmModel
from weightlift_ros.sim.dynamics import bias_torques, mass_matrix, step_inplace
from weightlift_ros.sim.geometry import clearance_at, link_sincos, travel_bound
from weightlift_ros.sim.pathtime import Profile
from weightlift_ros.sim.retrace import (
    CHECK_STEP,
    FOLDS,
    HOLD_SHARE,
    STRAIGHT,
    TRACK_SHARE,
    JointPath,
    Replay,
    Retrace,
    plan_retrace,
)

HOMED = "homed"
BRAKE, RETRACE, SETTLE = "brake", "retrace", "settle"
# m of travel the arm may trail the reference along its line before the reference slows
LAG_ALONG = 0.1
# per s: how fast the reference's time rate (0: waiting, 1: the profile's pace) may change
RATE_CHANGE = 4.0
# rad and rad/s: the straight move is near one of its postures on the way, and on to the next
VIA_TOLERANCE = 0.05
# rad/s: braking is done when every joint is slower (the reference starts from rest)
REST_SPEED = 0.05
# 1/s: braking's damping, a = -BRAKE_RATE qd. The move's own (2 zeta omega = 8/s, the first
# gains) took 0.35-1.1 s to stop an arm at the goal; this stops it in about 0.08 s, nearer where
# the trial ended (its torque clipped as every other phase's), and stays well damped under a
# realtime arm's lag (BRAKE_RATE x 30 ms < 1)
BRAKE_RATE = 24.0


@njit
def homing_torque(model: FloatArray, target: FloatArray, target_qd: FloatArray,
                  target_qdd: FloatArray, q: FloatArray, qd: FloatArray, omega: float,
                  zeta: float, v_max: float, payload: float, limit: float,
                  out: FloatArray) -> None:
    """The homing law's torque for the sample (q, qd) tracking (target, target_qd, target_qdd),
    within +-``limit``, into ``out``.

    Desired joint accelerations a = target_qdd + d (v_des - qd), v_des = target_qd + (k / d)
    (target - q), the correction bounded by ``v_max`` (k = omega^2, d = 2 zeta omega): about a
    still target, a = k e - d qd near it and a move at v_max at most far from it. tau = M(q) a +
    h(q, qd). A joint whose torque would exceed the limit is held at the limit and its
    acceleration left to the dynamics, one joint at a time, the worst first; the others' torques
    are then recomputed for the accelerations they still ask for (the rows of M a + h = tau
    solved for the held joints' accelerations). Clipping every joint at once instead lets a heavy
    arm at the top fold and wind its elbow (8 of 100 trial ends did not home at >= 1 kg with the
    straight move; this way 1)."""
    k, d = omega * omega, 2.0 * zeta * omega
    a = np.empty(3)
    for j in range(3):
        e = min(v_max, max(-v_max, (k / d) * (target[j] - q[j])))
        a[j] = target_qdd[j] + d * (target_qd[j] + e - qd[j])
    s1, c1, s2, c2, s3, c3 = link_sincos(q)
    w1 = qd[0]
    w2 = w1 + qd[1]
    w3 = w2 + qd[2]
    h1, h2, h3 = bias_torques(model, s1, c1, s2, c2, s3, c3, w1, w2, w3, model[P_G], payload)
    h = np.array([h1, h2, h3])
    m11, m21, m31, m22, m32, m33 = mass_matrix(model, s1, c1, s2, c2, s3, c3, payload)
    m = np.array([[m11, m21, m31], [m21, m22, m32], [m31, m32, m33]])
    tau = m @ a + h
    held = np.zeros(3, dtype=np.bool_)
    for _ in range(3):
        j, worst = -1, 0.0
        for i in range(3):
            if not held[i] and abs(tau[i]) - limit > worst:
                j, worst = i, abs(tau[i]) - limit
        if j < 0:
            break
        held[j] = True
        # the held joints' accelerations from their rows of M a + h = tau, the others' kept
        idx = np.nonzero(held)[0]
        n = len(idx)
        sys_m = np.empty((n, n))
        rhs = np.empty(n)
        for r in range(n):
            i = idx[r]
            rhs[r] = min(limit, max(-limit, tau[i])) - h[i]
            for col in range(3):
                if not held[col]:
                    rhs[r] -= m[i, col] * a[col]
            for cc in range(n):
                sys_m[r, cc] = m[i, idx[cc]]
        t_held = np.empty(n)
        for r in range(n):
            t_held[r] = min(limit, max(-limit, tau[idx[r]]))
        sol = np.linalg.solve(sys_m, rhs)
        for r in range(n):
            a[idx[r]] = sol[r]
        tau = m @ a + h
        for r in range(n):
            tau[idx[r]] = t_held[r]
    for j in range(3):
        out[j] = min(limit, max(-limit, tau[j]))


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
    acceleration: float = 4.0   # rad/s^2, the largest joint acceleration the retrace asks for
    clearance: float = 0.02     # m, the margin every line of the retrace keeps
    # replay the motion backwards where no slow way fits: off by default, since tracked on a
    # model it can still touch on an arm whose dynamics differ (1 of 2 tried on MuJoCo's)
    replay: bool = False

    @classmethod
    def from_parameters(cls, p: Callable[[str], float]) -> HomingSpec:
        """The spec from driver_adapter's ``homing_*`` parameters (``p(name)`` their values;
        seconds become nanoseconds)."""
        return cls(frequency=float(p("homing_frequency")), damping=float(p("homing_damping")),
                   speed=float(p("homing_speed")),
                   position_tolerance=float(p("homing_position_tolerance")),
                   velocity_tolerance=float(p("homing_velocity_tolerance")),
                   hold_ns=round(float(p("homing_hold")) * 1e9),
                   timeout_ns=round(float(p("homing_timeout")) * 1e9),
                   acceleration=float(p("homing_acceleration")),
                   clearance=float(p("homing_clearance")))


class HomingMove:
    """One homing move, fed the arm's samples in order: :meth:`answer` gives for each sample the
    torque to command, or None once the move has ended - then :attr:`homed_at` is the stamp of
    the sample it ended on (the next trial's t0), or :attr:`why` says why it failed.

    ``path``: the trial's path since the last reset (the braking samples are added to it). None
    or an empty one: no retrace, the PD law on the start straight away (the straight move)."""

    def __init__(self, arm: ArmModel, start: tuple[float, float, float], payload: float,
                 spec: HomingSpec, arena: Arena | None = None,
                 path: JointPath | None = None) -> None:
        self._model = arm.packed()
        self._arena = arena.packed() if arena is not None else None
        self._limit = arm.torque_limit
        self._dt = arm.step
        self._integrator = arm.integrator_code
        self._qd_now = np.zeros(3)
        self.replay = False                 # retracing the motion reversed in time
        self._start = np.array(start, dtype=np.float64)
        self.payload = float(payload)
        self.spec = spec
        self.path = path if arena is not None else None
        self.tau = np.zeros(3)
        self._zero = np.zeros(3)
        self.first: int | None = None       # stamp of the first sample
        self.inside_since: int | None = None
        self.homed_at: int | None = None
        self.why = ""
        self.answered = 0
        self.phase = BRAKE if self.path is not None else SETTLE
        self.plan: Retrace | None = None
        self.profile: Profile | Replay | None = None
        self._ref_t = 0.0                   # s of reference time along the profile
        self._rate = 0.0                    # reference time per arm time
        self._last_stamp = 0
        self.min_clearance = math.inf       # m, over the samples the move answered
        self.max_off = 0.0                  # m, the farthest the arm got off a retrace line
        self.min_clearance_retrace = math.inf   # m, from the retrace on (after the brake)
        # m, after the move first cleared the margin (off a contact it starts on)
        self.min_clearance_clear = math.inf
        self._cleared = False
        self.phases: dict[str, int] = {}    # stamp each phase began
        self._via: list[FloatArray] = []    # the straight move's postures before the start

    @property
    def ended(self) -> bool:
        return self.homed_at is not None or bool(self.why)

    def _fail(self, why: str) -> None:
        self.why = why

    def answer(self, stamp: int, q: FloatArray, qd: FloatArray) -> FloatArray | None:
        if self.ended:
            return None
        s = self.spec
        if self.first is None:
            self.first = stamp
            self._last_stamp = stamp
            self.phases[self.phase] = stamp
        dt = (stamp - self._last_stamp) * 1e-9
        self._last_stamp = stamp
        if self._arena is not None:
            c = clearance_at(self._model, self._arena, q)
            self.min_clearance = min(self.min_clearance, c)
            if self.phase != BRAKE:
                self.min_clearance_retrace = min(self.min_clearance_retrace, c)
                self._cleared = self._cleared or c >= s.clearance
                if self._cleared:
                    self.min_clearance_clear = min(self.min_clearance_clear, c)
        speed = float(np.max(np.abs(qd)))
        if stamp - self.first >= s.timeout_ns:
            err = float(np.max(np.abs(self._start - q)))
            self._fail(f"homing did not hold the start posture within {s.timeout_ns * 1e-9:g} s "
                       f"of arm time ({self.phase}): largest joint error {err:.3g} rad, largest "
                       f"speed {speed:.3g} rad/s (tolerances {s.position_tolerance:g} rad, "
                       f"{s.velocity_tolerance:g} rad/s)")
            return None
        if self.phase == BRAKE:
            assert self.path is not None
            self.path.add(q, qd)
            if speed > REST_SPEED:
                # (a replay reverses the braking too: braked as the move damps, its reversed
                # start asks no more than that of the arm)
                self._law(q, q, self._zero, self._zero, qd,
                          s.damping if s.replay else BRAKE_RATE / (2.0 * s.frequency))
                return self.tau
            self._qd_now = qd
            self._begin_retrace(stamp, q)
            if self.ended:
                return None
        if self.phase == RETRACE:
            assert self.profile is not None
            ref, ref_qd, ref_qdd = self.profile.at(self._ref_t)
            # the reference slows and waits while the arm is off its line by more than a
            # quarter of the margin, or behind it by more than LAG_ALONG (module docstring); its
            # rate changes at most RATE_CHANGE per s, and the law is fed the reference's true
            # velocity and acceleration under that rate
            a_pt, b_pt = self.profile.line_at(self._ref_t)
            u = b_pt - a_pt
            f = min(1.0, max(0.0, float((q - a_pt) @ u) / float(u @ u))) if u.any() else 0.0
            near = a_pt + f * u
            off = travel_bound(self._model, near, q)
            along = travel_bound(self._model, near, ref)
            want = min(1.0, max(0.0, 2.0 - off / (0.25 * s.clearance)),
                       max(0.0, 2.0 - along / LAG_ALONG))
            if self.replay:
                want = 1.0      # the motion is feasible at its own pace only
            step = RATE_CHANGE * dt
            rate = self._rate + min(step, max(-step, want - self._rate))
            rate_dot = (rate - self._rate) / dt if dt > 0.0 else 0.0
            self._rate = rate
            self.max_off = max(self.max_off, off)
            self._law(q, ref, rate * ref_qd, rate * rate * ref_qdd + rate_dot * ref_qd, qd)
            self._ref_t += rate * dt
            if self._ref_t >= self.profile.duration:
                self.phase = SETTLE
                self.phases[SETTLE] = stamp
            return self.tau
        err = float(np.max(np.abs(self._start - q)))
        if err <= s.position_tolerance and speed <= s.velocity_tolerance:
            if self.inside_since is None:
                self.inside_since = stamp
            if stamp - self.inside_since >= s.hold_ns:
                self.homed_at = stamp
                return None
        else:
            self.inside_since = None
        self._law(q, self._target(q, qd, self._via), self._zero, self._zero, qd)
        return self.tau

    def _law(self, q: FloatArray, target: FloatArray, target_qd: FloatArray,
             target_qdd: FloatArray, qd: FloatArray, zeta: float | None = None) -> None:
        s = self.spec
        homing_torque(self._model, target, target_qd, target_qdd, q, qd, s.frequency,
                      s.damping if zeta is None else zeta, s.speed, self.payload, self._limit,
                      self.tau)
        self.answered += 1

    def _predict(self, replay: Replay, q: FloatArray, qd: FloatArray) -> float:
        """The smallest clearance of the replay tracked on the arm's model, from (q, qd)."""
        assert self._arena is not None
        s = self.spec
        q, qd, tau = q.copy(), qd.copy(), np.zeros(3)
        worst = math.inf
        for k in range(round(replay.duration / self._dt) + 1):
            ref, ref_qd, ref_qdd = replay.at(k * self._dt)
            homing_torque(self._model, ref, ref_qd, ref_qdd, q, qd, s.frequency, s.damping,
                          s.speed, self.payload, self._limit, tau)
            step_inplace(self._model, self._integrator, self._dt, q, qd, tau, self.payload)
            worst = min(worst, clearance_at(self._model, self._arena, q))
        return worst

    def _target(self, q: FloatArray, qd: FloatArray, targets: list[FloatArray]) -> FloatArray:
        """The straight move's target now: the first of ``targets`` (dropped once the arm is
        near it and slow), the start after them."""
        if targets and (float(np.max(np.abs(targets[0] - q))) <= VIA_TOLERANCE
                        and float(np.max(np.abs(qd))) <= VIA_TOLERANCE):
            targets.pop(0)
        return targets[0] if targets else self._start

    def _predict_straight(self, q: FloatArray, qd: FloatArray, left: float,
                          targets: list[FloatArray]) -> tuple[float, bool]:
        """(the smallest clearance that counts, homed) of the straight move through ``targets``
        from (q, qd) on the arm's model within ``left`` s: until the arm is clear by the margin
        its clearance may not drop more than CHECK_STEP below where it starts (then: -inf),
        after that it counts."""
        assert self._arena is not None
        s = self.spec
        q, qd, tau, z = q.copy(), qd.copy(), np.zeros(3), np.zeros(3)
        targets = list(targets)
        c0 = clearance_at(self._model, self._arena, q)
        off = c0 >= s.clearance
        worst = math.inf
        inside = 0
        for _ in range(int(left / self._dt)):
            homing_torque(self._model, self._target(q, qd, targets), z, z, q, qd, s.frequency,
                          s.damping, s.speed, self.payload, self._limit, tau)
            step_inplace(self._model, self._integrator, self._dt, q, qd, tau, self.payload)
            c = clearance_at(self._model, self._arena, q)
            if not off:
                if c < c0 - CHECK_STEP:
                    return -math.inf, False
                off = c >= s.clearance
                continue
            worst = min(worst, c)
            if worst < 0.5 * s.clearance:
                return worst, False
            held = (float(np.max(np.abs(self._start - q))) <= s.position_tolerance
                    and float(np.max(np.abs(qd))) <= s.velocity_tolerance)
            inside = inside + 1 if held else 0
            if inside * self._dt * 1e9 >= s.hold_ns:
                return worst, True
        return worst, False

    def _begin_retrace(self, stamp: int, q: FloatArray) -> None:
        assert self.path is not None and self._arena is not None
        s = self.spec
        plan = plan_retrace(self._model, self._arena, self.path.points(), q, self._start,
                            s.clearance, self.payload, HOLD_SHARE * self._limit)
        self.plan = plan
        why = plan.why
        left = (s.timeout_ns - (stamp - (self.first or stamp))) * 1e-9
        if not why:
            profile = Profile(self._model, plan.waypoints, s.speed, s.acceleration,
                              self.payload, TRACK_SHARE * self._limit)
            why = profile.why + (f"; {plan.note}" if profile.why and plan.note else "")
            if not why and profile.duration > left:
                why = (f"the way back takes {profile.duration:.1f} s within the torque limit "
                       f"with {self.payload:g} kg, more than the {left:.1f} s of homing_timeout "
                       f"left")
            self.profile = profile
        motion = self.path.motion()
        if why and motion is not None and s.replay:
            # the arm's own motion since the reset (braking included), backwards: it starts
            # where the arm rests now and takes the torques the trial took (for the payload it
            # had: tracked first on the model, and taken only if that stays clear by half the
            # margin all the way)
            replay = Replay(motion, self._dt)
            worst = self._predict(replay, q, self._qd_now)
            if worst >= 0.5 * s.clearance:
                self.profile = replay
                self.replay = True
                self._rate = 1.0    # at its own pace from the first sample, as on the model
                why = ""
            else:
                why += (f"; nor can its motion be replayed backwards with {self.payload:g} kg "
                        f"(on the model it comes within {worst * 1e3:.0f} mm)")
        if why:
            # no way that can be held: the straight move (the law on the start, letting a heavy
            # arm fall the way it pulls), taken only if on the model from here it homes and
            # keeps clear - off a contact first getting no closer than it starts, then by half
            # the margin (the arm against an obstacle it swung into, which holds it up)
            # straight to the start, or first folded where the shoulder hangs (the load near
            # the shoulder, the links far from every obstacle)
            for targets in [[], *([np.array([self._start[0], f2, f3])] for f2, f3 in FOLDS)]:
                worst, homes = self._predict_straight(q, self._qd_now, left, targets)
                if homes:
                    break
            if homes:
                self._via = targets
                self.plan = Retrace(np.array([q, self._start]), worst,
                                    clearance_at(self._model, self._arena, q), kind=STRAIGHT)
                self.profile = None
                self.phase = SETTLE
                self.phases[SETTLE] = stamp
                return
            why += f"; nor does the straight move keep clear ({worst * 1e3:.0f} mm on the model)"
        if why:
            # before moving off: the arm stays braked where it is
            self._fail(f"homing cannot retrace: {why}")
            return
        self.phase = RETRACE
        self.phases[RETRACE] = stamp
