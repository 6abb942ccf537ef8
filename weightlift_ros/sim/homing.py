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

import itertools
import math
from dataclasses import dataclass

import numpy as np

from weightlift_ros.jit import leaf
from weightlift_ros.model.units import FloatArray
from weightlift_ros.model.world import P_G, Arena, ArmModel
from weightlift_ros.sim.dynamics import bias_torques, mass_matrix
from weightlift_ros.sim.geometry import (
    clearance_at,
    limit_clearance,
    link_sincos,
    segment_clearance,
    travel_bound,
)

HOMED = "homed"
FOLDED = "folded"
# (elbow, wrist) folds a heavy arm is turned in when its path back takes too much torque: the
# tip near the shoulder (a near-triangle either way), or a Z
FOLDS = ((2.0, 2.0), (-2.0, -2.0), (2.3, 2.3), (-2.3, -2.3), (2.4, -2.4), (-2.4, 2.4))
BRAKE, RETRACE, SETTLE = "brake", "retrace", "settle"
# m of arm travel between two configurations a line's clearance check looks at
CHECK_STEP = 0.005
# rad from an elbow or wrist limit that a path point must keep to count as clear
LIMIT_MARGIN = 0.02
# the share of the torque limit that holding the arm still anywhere on a line may take: the rest
# is left for accelerating along it and for correcting
HOLD_SHARE = 0.8
# the share of the torque limit the retrace's planned torque may take (the rest corrects)
TRACK_SHARE = 0.9
# points of a line at which its profile's torque is checked; the slowest scale a line gets
PROFILE_POINTS = 40
MIN_SCALE = 0.05
# m of travel the arm may trail the reference along its line before the reference slows
LAG_ALONG = 0.1
# per s: how fast the reference's time rate (0: waiting, 1: the profile's pace) may change
RATE_CHANGE = 4.0
# rad/s: braking is done when every joint is slower (the reference starts from rest)
REST_SPEED = 0.05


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
    a = target_qdd + d * (target_qd + np.clip((k / d) * (target - q), -v_max, v_max) - qd)
    s1, c1, s2, c2, s3, c3 = link_sincos(q)
    w1 = float(qd[0])
    w2 = w1 + float(qd[1])
    w3 = w2 + float(qd[2])
    h = np.array(bias_torques(model, s1, c1, s2, c2, s3, c3, w1, w2, w3, model[P_G], payload))
    m11, m21, m31, m22, m32, m33 = mass_matrix(model, s1, c1, s2, c2, s3, c3, payload)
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


@leaf
def line_hold_torque(model: FloatArray, qa: FloatArray, qb: FloatArray, step: float,
                     payload: float, scratch: FloatArray) -> float:
    """The largest joint torque that holds the arm still against gravity at configurations no
    more than ``step`` m of travel apart on the joint-space line from qa to qb."""
    n = max(1, int(math.ceil(travel_bound(model, qa, qb) / step)))  # noqa: RUF046
    best = 0.0
    for s in range(n + 1):
        f = s / n
        scratch[0] = qa[0] + f * (qb[0] - qa[0])
        scratch[1] = qa[1] + f * (qb[1] - qa[1])
        scratch[2] = qa[2] + f * (qb[2] - qa[2])
        s1, c1, s2, c2, s3, c3 = link_sincos(scratch)
        g1, g2, g3 = bias_torques(model, s1, c1, s2, c2, s3, c3, 0.0, 0.0, 0.0, model[P_G],
                                  payload)
        best = max(best, max(abs(g1), max(abs(g2), abs(g3))))
    return best


class JointPath:
    """The joint path of a trial since the reset, as homing retraces it: a sample is kept once
    the arm has moved ``spacing`` m (:func:`travel_bound`) from the last one kept, so memory
    grows with the distance travelled, not with time; past ``capacity`` points every other one is
    dropped and the spacing doubled. The path ends at the last sample clear of every obstacle by
    ``margin`` m and of the joint limits by LIMIT_MARGIN: after the first sample that is not, it
    takes no more (``clear`` False)."""

    def __init__(self, model: FloatArray, arena: FloatArray, margin: float,
                 spacing: float = 0.05, capacity: int = 4000) -> None:
        self._model, self._arena = model, arena
        self.margin, self.spacing, self.capacity = margin, spacing, capacity
        self._pts = np.zeros((capacity + 1, 3))
        self.n = 0
        self.clear = True
        self._last = np.zeros(3)        # the newest clear sample, kept or not
        self._have_last = False

    def restart(self, q: FloatArray) -> None:
        """A new path from q (the posture a reset homed to)."""
        self.n = 0
        self.clear = True
        self._have_last = False
        self.add(q)

    def is_clear(self, q: FloatArray) -> bool:
        return (clearance_at(self._model, self._arena, q) >= self.margin
                and limit_clearance(self._model, q) >= LIMIT_MARGIN)

    def add(self, q: FloatArray) -> None:
        if not self.clear:
            return
        if not self.is_clear(q):
            self.clear = False
            if self._have_last:
                self._keep(self._last)
            return
        self._last[:] = q
        self._have_last = True
        if self.n == 0 or travel_bound(self._model, self._pts[self.n - 1], q) >= self.spacing:
            self._keep(q)

    def _keep(self, q: FloatArray) -> None:
        if self.n and np.array_equal(self._pts[self.n - 1], q):
            return
        if self.n == self.capacity:
            # halve: every other point, and the newest always kept
            kept = self._pts[0:self.n:2].copy()
            self.n = len(kept)
            self._pts[:self.n] = kept
            self.spacing *= 2.0
        self._pts[self.n] = q
        self.n += 1

    def points(self) -> FloatArray:
        """The kept points, first to last, and the newest clear sample after them."""
        pts = self._pts[:self.n]
        if self._have_last and self.clear and (not self.n or not np.array_equal(pts[-1],
                                                                               self._last)):
            pts = np.vstack([pts, self._last])
        return pts.copy()


@dataclass(frozen=True)
class Retrace:
    """A planned way home: joint-space lines through ``waypoints`` (first: where the arm is);
    ``clearance`` the smallest checked clearance of its lines after the first (m), ``off`` that of
    the first (the move off a contact), or ``why`` no way was found."""

    waypoints: FloatArray
    clearance: float
    off: float
    why: str = ""
    kind: str = "retrace"       # or FOLDED: the path's lines would take too much torque


def plan_retrace(model: FloatArray, arena: FloatArray, path: FloatArray, q: FloatArray,
                 start: FloatArray, margin: float, payload: float, hold: float) -> Retrace:
    """The way from q back along ``path`` (its points from the start on, as :class:`JointPath`
    keeps them) to ``start`` (module docstring, phase 2). The first line, off where the arm is,
    may start closer than the margin (on a contact) but gets no closer than it starts; every
    other line keeps the margin along its whole length. A shortcut is taken only where holding
    the arm still anywhere on it takes at most ``hold`` Nm (the path's own lines are taken
    whatever they take: the trial went that way)."""
    scratch = np.zeros(3)
    pts = np.asarray(path, dtype=np.float64).reshape(-1, 3)
    if not len(pts) or not np.array_equal(pts[0], start):
        pts = np.vstack([start, pts])
    here = min(clearance_at(model, arena, q), margin)
    # the move off: to the newest path point a straight line reaches without getting closer
    off, best = -1, -math.inf
    for i in range(len(pts) - 1, max(-1, len(pts) - 41), -1):
        c = segment_clearance(model, arena, q, pts[i], CHECK_STEP, scratch)
        if c >= here - CHECK_STEP:
            off, best = i, c
            break
    if off < 0:
        return Retrace(np.array([q]), -math.inf, -math.inf,
                       f"no straight way off the posture q = {np.round(q, 3).tolist()} (clearance "
                       f"{here * 1e3:.0f} mm) to the trial's path that stays clear")
    # the path back from there, shortcut: from each point the farthest one toward the start
    # whose line keeps the margin and the hold bound (found by halving; the next point is the
    # fallback: the path's own line)
    back = pts[off::-1]
    ways = [q, back[0]]
    worst = math.inf

    def fits(a: FloatArray, b: FloatArray) -> float:
        """The line's clearance if it keeps the margin and the hold bound, else -inf."""
        c = segment_clearance(model, arena, a, b, CHECK_STEP, scratch)
        if c < margin or line_hold_torque(model, a, b, CHECK_STEP, payload, scratch) > hold:
            return -math.inf
        return c

    i = 0
    heavy = False
    while i < len(back) - 1:
        lo, hi = i + 1, len(back) - 1
        j, cj = lo, segment_clearance(model, arena, back[i], back[lo], CHECK_STEP, scratch)
        c_hi = fits(back[i], back[hi])
        if c_hi >= margin:
            j, cj = hi, c_hi
        else:
            while hi - lo > 1:
                mid = (lo + hi) // 2
                c = fits(back[i], back[mid])
                if c >= margin:
                    lo, j, cj = mid, mid, c
                else:
                    hi = mid
        worst = min(worst, cj)
        heavy = heavy or line_hold_torque(model, back[i], back[j], CHECK_STEP, payload,
                                          scratch) > hold
        ways.append(back[j])
        i = j
    if heavy:
        # the path's own lines take more than the hold bound somewhere (the trial swung through
        # there): fold the arm where it is, turn it folded - its load close to the shoulder -
        # and unfold it hanging, if every line of that keeps the margin and the bound
        head = ways[:2] if here < margin else ways[:1]
        for f2, f3 in FOLDS:
            at = head[-1]
            legs = [at, np.array([at[0], f2, f3]), np.array([start[0], f2, f3]), start]
            cs = [fits(a, b) for a, b in itertools.pairwise(legs)]
            if min(cs) >= margin:
                return Retrace(np.array([*head[:-1], *legs]), min(cs), best, kind=FOLDED)
    return Retrace(np.array(ways), worst, best)


def _trapezoid(t: float, dist: float, v: float, acc: float) -> tuple[float, float, float]:
    """(s, ds/dt, d2s/dt2) at time t of a rest-to-rest move over ``dist`` at most v and acc."""
    ta = v / acc
    tc = dist / v - ta                 # cruise time (0 for a triangle)
    if t < ta:
        return 0.5 * acc * t * t, acc * t, acc
    if t < ta + tc:
        return 0.5 * acc * ta * ta + v * (t - ta), v, 0.0
    r = max(0.0, 2.0 * ta + tc - t)
    return dist - 0.5 * acc * r * r, acc * r, -acc


class Profile:
    """Rest-to-rest moves along the lines through ``waypoints``, each a trapezoid in the largest
    joint's angle: at most ``speed`` rad/s and ``acceleration`` rad/s^2 on every joint, and each
    line slowed (time-scaled by f: speed f v, acceleration f^2 a) until the torque the move takes
    through the arm's dynamics, for ``payload``, stays within ``budget`` Nm at every one of
    PROFILE_POINTS points of it: tau = f^2 (M qdd + c) + g along a line, so f follows from each
    joint's bound."""

    def __init__(self, model: FloatArray, waypoints: FloatArray, speed: float,
                 acceleration: float, payload: float, budget: float) -> None:
        w = np.asarray(waypoints, dtype=np.float64)
        self.waypoints = w
        self._legs: list[tuple[float, FloatArray, FloatArray, float, float, float]] = []
        self.why = ""       # a line no slowing makes fit: holding the arm on it takes more
        t = 0.0
        for a, b in itertools.pairwise(w):
            dist = float(np.max(np.abs(b - a)))
            if dist == 0.0:
                continue
            f2, hold, where = self._scale(model, a, b, dist, speed, acceleration, payload,
                                          budget)
            if f2 <= 0.0 and not self.why:
                self.why = (f"holding the arm still at q = {np.round(where, 2).tolist()} on the "
                            f"way back takes {hold:.0f} Nm with {payload:g} kg, more than "
                            f"{budget:.0f} Nm: the trial passed there only by swinging")
            f = math.sqrt(max(f2, MIN_SCALE * MIN_SCALE))
            acc = f * f * acceleration
            v = min(f * speed, math.sqrt(dist * acc))    # a triangle when short
            self._legs.append((t, a, (b - a) / dist, dist, v, acc))
            t += dist / v + v / acc
        self.duration = t

    @staticmethod
    def _scale(model: FloatArray, a: FloatArray, b: FloatArray, dist: float, speed: float,
               acceleration: float, payload: float,
               budget: float) -> tuple[float, float, FloatArray]:
        """(f^2, the largest holding torque, where) for the line from a to b."""
        u = (b - a) / dist
        v = min(speed, math.sqrt(dist * acceleration))
        ta = v / acceleration
        dur = dist / v + ta
        f2, hold, where = 1.0, 0.0, a
        for t in np.linspace(0.0, dur, PROFILE_POINTS):
            s, sd, sdd = _trapezoid(t, dist, v, acceleration)
            q, qd, qdd = a + s * u, sd * u, sdd * u
            s1, c1, s2, c2, s3, c3 = link_sincos(q)
            w1 = float(qd[0])
            w2 = w1 + float(qd[1])
            w3 = w2 + float(qd[2])
            full = np.array(bias_torques(model, s1, c1, s2, c2, s3, c3, w1, w2, w3, model[P_G],
                                         payload))
            g = np.array(bias_torques(model, s1, c1, s2, c2, s3, c3, 0.0, 0.0, 0.0, model[P_G],
                                      payload))
            m11, m21, m31, m22, m32, m33 = mass_matrix(model, s1, c1, s2, c2, s3, c3, payload)
            m = np.array([[m11, m21, m31], [m21, m22, m32], [m31, m32, m33]])
            dyn = m @ qdd + full - g            # the part that scales with f^2
            if float(np.max(np.abs(g))) > hold:
                hold, where = float(np.max(np.abs(g))), q
            for j in range(3):
                if dyn[j] > 0.0:
                    f2 = min(f2, (budget - g[j]) / dyn[j])
                elif dyn[j] < 0.0:
                    f2 = min(f2, (budget + g[j]) / -dyn[j])
        return f2, hold, where

    def _leg(self, t: float) -> int:
        return max(i for i, lg in enumerate(self._legs) if lg[0] <= t)

    def line_at(self, t: float) -> tuple[FloatArray, FloatArray]:
        """The ends of the line the reference is on at time t."""
        if not self._legs:
            return self.waypoints[-1], self.waypoints[-1]
        _, a, u, dist, _, _ = self._legs[self._leg(min(t, self.duration))]
        return a, a + dist * u

    def at(self, t: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(q, qd, qdd) of the reference at time t (s from its start)."""
        if not self._legs or t >= self.duration:
            z = np.zeros(3)
            return self.waypoints[-1].copy(), z, z.copy()
        leg = self._leg(t)
        t0, a, u, dist, v, acc = self._legs[leg]
        s, sd, sdd = _trapezoid(t - t0, dist, v, acc)
        return a + s * u, sd * u, sdd * u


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
        self.profile: Profile | None = None
        self._ref_t = 0.0                   # s of reference time along the profile
        self._rate = 0.0                    # reference time per arm time
        self._last_stamp = 0
        self.min_clearance = math.inf       # m, over the samples the move answered
        self.max_off = 0.0                  # m, the farthest the arm got off a retrace line
        self.min_clearance_retrace = math.inf   # m, from the retrace on (after the brake)
        self.phases: dict[str, int] = {}    # stamp each phase began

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
            self.path.add(q)
            if speed > REST_SPEED:
                self._law(q, q, self._zero, self._zero, qd)
                return self.tau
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
        self._law(q, self._start, self._zero, self._zero, qd)
        return self.tau

    def _law(self, q: FloatArray, target: FloatArray, target_qd: FloatArray,
             target_qdd: FloatArray, qd: FloatArray) -> None:
        s = self.spec
        homing_torque(self._model, target, target_qd, target_qdd, q, qd, s.frequency, s.damping,
                      s.speed, self.payload, self._limit, self.tau)
        self.answered += 1

    def _begin_retrace(self, stamp: int, q: FloatArray) -> None:
        assert self.path is not None and self._arena is not None
        s = self.spec
        plan = plan_retrace(self._model, self._arena, self.path.points(), q, self._start,
                            s.clearance, self.payload, HOLD_SHARE * self._limit)
        self.plan = plan
        if plan.why:
            self._fail(f"homing cannot retrace: {plan.why}")
            return
        self.profile = Profile(self._model, plan.waypoints, s.speed, s.acceleration,
                               self.payload, TRACK_SHARE * self._limit)
        if self.profile.why:
            # before moving off: the arm stays braked where it is
            self._fail(f"homing cannot retrace: {self.profile.why}")
            return
        left = (s.timeout_ns - (stamp - (self.first or stamp))) * 1e-9
        if self.profile.duration > left:
            self._fail(f"homing cannot retrace: the way back takes {self.profile.duration:.1f} s "
                       f"within the torque limit with {self.payload:g} kg, more than the "
                       f"{left:.1f} s of homing_timeout left")
            return
        self.phase = RETRACE
        self.phases[RETRACE] = stamp
