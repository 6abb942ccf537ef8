"""How fast the homing move's reference goes along its lines (:class:`Profile`; the lines are
:func:`weightlift_ros.sim.retrace.plan_retrace`'s, :mod:`weightlift_ros.sim.homing` tracks them):
rest to rest on each line, as fast as the torque budget lets the arm go there.

Along a line q(s) = a + s u (s in rad of its largest joint, |u|_max = 1) the arm's dynamics are
tau = M(q) u s'' + C(q, u) s'^2 + g(q), each joint's torque affine in s'' for a given s'^2. At each
of the line's points, a step CHECK_STEP rad apart, that bounds s'' between the joints' limits, and
s'^2 by the largest value at which those bounds still meet (and by ``speed``^2); s'' also stays
within +-``acceleration``. The fastest s'(s) under them is the lower of a forward pass at the
largest s'' from rest and a backward pass at the largest deceleration to rest (the phase-plane
method of time-optimal path parametrization). Why not the trapezoid in time scaled uniformly
until its torque fit (the first way here): a line from the goal down swings the stretched arm
through horizontal, where holding it alone takes most of the budget, and one scale for the whole
line made all of it as slow as that point (the imitation trial's goal end at 4 rad/s and 16
rad/s^2: 3.0 s of reference that way, 2.4 s this way).
"""

from __future__ import annotations

import bisect
import itertools
import math

import numpy as np

from weightlift_ros.jit import leaf
from weightlift_ros.model.units import FloatArray
from weightlift_ros.model.world import P_G
from weightlift_ros.sim.dynamics import bias_torques, mass_matrix
from weightlift_ros.sim.geometry import link_sincos

# rad of the line's largest joint between the points at which the torque bounds are evaluated
CHECK_STEP = 0.01
# bisection steps for the largest feasible s'^2 at a point
SPEED_BISECTIONS = 30
# at most this many rounds of the passes, each slower where a step left its bounds
PASSES = 40


def _terms(model: FloatArray, q: FloatArray, u: FloatArray,
           payload: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(M u, C(q, u), g) at q: tau = (M u) s'' + C s'^2 + g along the line's direction u."""
    s1, c1, s2, c2, s3, c3 = link_sincos(q)
    w1 = float(u[0])
    w2 = w1 + float(u[1])
    w3 = w2 + float(u[2])
    g = np.array(bias_torques(model, s1, c1, s2, c2, s3, c3, 0.0, 0.0, 0.0, model[P_G], payload))
    full = np.array(bias_torques(model, s1, c1, s2, c2, s3, c3, w1, w2, w3, model[P_G], payload))
    m11, m21, m31, m22, m32, m33 = mass_matrix(model, s1, c1, s2, c2, s3, c3, payload)
    mu = np.array([m11 * u[0] + m21 * u[1] + m31 * u[2], m21 * u[0] + m22 * u[1] + m32 * u[2],
                   m31 * u[0] + m32 * u[1] + m33 * u[2]])
    return mu, full - g, g


@leaf
def _bounds(mu: FloatArray, c: FloatArray, g: FloatArray, k: int, x: float, budget: float,
            acc: float) -> tuple[float, float]:
    """(lowest, highest) s'' at point k and s'^2 = x within +-budget on every joint and +-acc
    (lo > hi: none)."""
    lo, hi = -acc, acc
    for j in range(3):
        rest = c[k, j] * x + g[k, j]
        m = mu[k, j]
        if abs(m) < 1e-12:
            if abs(rest) > budget:
                return 1.0, -1.0
            continue
        a, b = (-budget - rest) / m, (budget - rest) / m
        if m < 0.0:
            a, b = b, a
        lo, hi = max(lo, a), min(hi, b)
    return lo, hi


@leaf
def _speed_cap(mu: FloatArray, c: FloatArray, g: FloatArray, top: float, budget: float,
               acc: float, cap: FloatArray) -> None:
    """Into ``cap``: the largest s'^2 <= top at each point at which some s'' keeps the bounds
    (0 where the arm cannot even be held still)."""
    for k in range(len(cap)):
        lo, hi = _bounds(mu, c, g, k, 0.0, budget, acc)
        if lo > hi:
            cap[k] = 0.0
            continue
        lo, hi = _bounds(mu, c, g, k, top, budget, acc)
        if lo <= hi:
            cap[k] = top
            continue
        ok, bad = 0.0, top
        for _ in range(SPEED_BISECTIONS):
            mid = 0.5 * (ok + bad)
            lo, hi = _bounds(mu, c, g, k, mid, budget, acc)
            if lo <= hi:
                ok = mid
            else:
                bad = mid
        cap[k] = ok


@leaf
def _fastest(mu: FloatArray, c: FloatArray, g: FloatArray, cap: FloatArray, ds: float,
             budget: float, acc: float, fwd: FloatArray, x: FloatArray) -> None:
    """Into ``x``: the fastest s'^2 at each point under ``cap`` (module docstring): forward at the
    largest acceleration from rest, backward at the largest deceleration to rest, the lower of
    the two, each step's acceleration within the bounds at both its ends; where a step still
    leaves them (where the passes meet, or along the cap), slower there and the passes again."""
    n = len(cap) - 1
    for _ in range(PASSES):
        fwd[0] = 0.0
        for i in range(n):
            hi = min(_bounds(mu, c, g, i, fwd[i], budget, acc)[1],
                     _bounds(mu, c, g, i + 1, fwd[i], budget, acc)[1])
            fwd[i + 1] = min(cap[i + 1], max(0.0, fwd[i] + 2.0 * ds * max(hi, 0.0)))
        x[n] = 0.0
        for i in range(n, 0, -1):
            lo = max(_bounds(mu, c, g, i, x[i], budget, acc)[0],
                     _bounds(mu, c, g, i - 1, x[i], budget, acc)[0])
            x[i - 1] = min(fwd[i - 1], max(0.0, x[i] - 2.0 * ds * min(lo, 0.0)))
        x[0] = 0.0
        violated = False
        for i in range(n):
            sdd = (x[i + 1] - x[i]) / (2.0 * ds)
            for k in (i, i + 1):
                lo, hi = _bounds(mu, c, g, k, x[k], budget, acc)
                if sdd < lo - 1e-9 or sdd > hi + 1e-9:
                    cap[i] = 0.9 * x[i]
                    cap[i + 1] = 0.9 * x[i + 1]
                    violated = True
        if not violated:
            return


class Profile:
    """Rest-to-rest moves along the lines through ``waypoints`` (module docstring): the largest
    joint at most ``speed`` rad/s and ``acceleration`` rad/s^2 (every other joint less), the torque
    the move takes through the arm's dynamics, for ``payload``, within ``budget`` Nm at every
    point checked. ``why``: a line on which holding the arm still takes more than the budget."""

    def __init__(self, model: FloatArray, waypoints: FloatArray, speed: float,
                 acceleration: float, payload: float, budget: float) -> None:
        w = np.asarray(waypoints, dtype=np.float64)
        self.waypoints = w
        # per line: (start time, a, u, s at each point, s'^2 at each point, time at each point)
        self._legs: list[tuple[float, FloatArray, FloatArray, FloatArray, FloatArray,
                               FloatArray]] = []
        self.starts: list[float] = []     # s: when the reference leaves each line's start
        self.why = ""
        t = 0.0
        for a, b in itertools.pairwise(w):
            dist = float(np.max(np.abs(b - a)))
            if dist == 0.0:
                continue
            u = (b - a) / dist
            s, x = self._line(model, a, u, dist, speed, acceleration, payload, budget)
            times = np.zeros(len(s))
            for i in range(len(s) - 1):
                v = math.sqrt(x[i]) + math.sqrt(x[i + 1])
                # rest at both ends of one step (a line a step long): at the acceleration bound
                times[i + 1] = times[i] + (2.0 * (s[i + 1] - s[i]) / v if v > 0.0 else
                                           2.0 * math.sqrt((s[i + 1] - s[i]) / acceleration))
            self.starts.append(t)
            self._legs.append((t, a, u, s, x, times))
            t += float(times[-1])
        self.duration = t

    def _line(self, model: FloatArray, a: FloatArray, u: FloatArray, dist: float, speed: float,
              acceleration: float, payload: float,
              budget: float) -> tuple[FloatArray, FloatArray]:
        """The line's points (s) and the fastest s'^2 at each."""
        n = max(1, math.ceil(dist / CHECK_STEP))
        s = np.linspace(0.0, dist, n + 1)
        mu, c, g = (np.zeros((n + 1, 3)) for _ in range(3))
        hold, where = 0.0, a
        for i, si in enumerate(s):
            mu[i], c[i], g[i] = _terms(model, a + si * u, u, payload)
            if float(np.max(np.abs(g[i]))) > hold:
                hold, where = float(np.max(np.abs(g[i]))), a + si * u
        if hold > budget and not self.why:
            self.why = (f"holding the arm still at q = {np.round(where, 2).tolist()} on the way "
                        f"back takes {hold:.0f} Nm with {payload:g} kg, more than {budget:.0f} "
                        f"Nm: the trial passed there only by swinging")
        cap = np.zeros(n + 1)
        _speed_cap(mu, c, g, speed * speed, budget, acceleration, cap)
        x = np.zeros(n + 1)
        _fastest(mu, c, g, cap, dist / n, budget, acceleration, np.zeros(n + 1), x)
        if self.why:
            # a line that cannot be held is not taken: a slow reference keeps the interface
            x = np.minimum(x, (0.05 * speed) ** 2)
            x[0] = x[n] = 0.0
        return s, x

    def _leg(self, t: float) -> int:
        return max(0, bisect.bisect_right(self.starts, t) - 1)

    def line_at(self, t: float) -> tuple[FloatArray, FloatArray]:
        """The ends of the line the reference is on at time t."""
        if not self._legs:
            return self.waypoints[-1], self.waypoints[-1]
        _, a, u, s, _, _ = self._legs[self._leg(min(t, self.duration))]
        return a, a + float(s[-1]) * u

    def at(self, t: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(q, qd, qdd) of the reference at time t (s from its start)."""
        if not self._legs or t >= self.duration:
            z = np.zeros(3)
            return self.waypoints[-1].copy(), z, z.copy()
        t0, a, u, s, x, times = self._legs[self._leg(t)]
        tau = t - t0
        i = min(len(s) - 2, max(0, int(np.searchsorted(times, tau, side="right")) - 1))
        tau = min(tau - float(times[i]), float(times[i + 1] - times[i]))
        ds = float(s[i + 1] - s[i])
        sdd = (float(x[i + 1]) - float(x[i])) / (2.0 * ds)
        v0 = math.sqrt(float(x[i]))
        if v0 == 0.0 and x[i + 1] == 0.0:
            sdd = 4.0 * ds / float(times[i + 1] - times[i]) ** 2    # the one-step line's
            half = 0.5 * float(times[i + 1] - times[i])
            sd = sdd * tau if tau < half else sdd * (2.0 * half - tau)
            pos = (0.5 * sdd * tau * tau if tau < half
                   else ds - 0.5 * sdd * (2.0 * half - tau) ** 2)
            return a + (float(s[i]) + pos) * u, sd * u, (sdd if tau < half else -sdd) * u
        sd = v0 + sdd * tau
        pos = float(s[i]) + v0 * tau + 0.5 * sdd * tau * tau
        return a + pos * u, sd * u, sdd * u
