"""The way a homing move takes back to the start (docs/interfaces.md, "A bare arm and its
adapter"; :mod:`weightlift_ros.sim.homing` runs it): the joint path a trial took, kept as the arm
moves (:class:`JointPath`), the straight joint-space lines back along it that keep the clearance
margin (:func:`plan_retrace`; how fast along them: :mod:`weightlift_ros.sim.pathtime`).
Plain numpy and the core's compiled formulas, no ROS.
"""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import dataclass

import numpy as np

from weightlift_ros.jit import leaf
from weightlift_ros.model.units import FloatArray
from weightlift_ros.model.world import P_G
from weightlift_ros.sim.dynamics import bias_torques
from weightlift_ros.sim.geometry import (
    clearance_at,
    limit_clearance,
    link_sincos,
    segment_clearance,
    travel_bound,
)
from weightlift_ros.sim.holdable import holdable_way, unholdable_note

FOLDED = "folded"
PLANNED = "planned"
STRAIGHT = "straight"   # no way found: the straight move, if on the model it keeps clear
# shares of the hold bound the planned way (sim/holdable.py) tries, in turn
PLANNED_HOLD = (0.75, 1.0)
# (elbow, wrist) folds a heavy arm is turned in when its path back takes too much torque: the
# tip near the shoulder (a near-triangle either way), or a Z
FOLDS = ((2.0, 2.0), (-2.0, -2.0), (2.3, 2.3), (-2.3, -2.3), (2.4, -2.4), (-2.4, 2.4))
# m of arm travel between two configurations a line's clearance check looks at
CHECK_STEP = 0.005
# rad from an elbow or wrist limit that a path point must keep to count as clear
LIMIT_MARGIN = 0.02
# the share of the torque limit that holding the arm still anywhere on a line may take: the rest
# is left for accelerating along it and for correcting
HOLD_SHARE = 0.8
# the share of the torque limit the retrace's planned torque may take (the rest corrects)
TRACK_SHARE = 0.9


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
                 spacing: float = 0.05, capacity: int = 4000, samples: int = 30000) -> None:
        self._model, self._arena = model, arena
        self.margin, self.spacing, self.capacity = margin, spacing, capacity
        self._pts = np.zeros((capacity + 1, 3))
        self.n = 0
        # every sample's (q, qd) too, while they fit: the motion itself, which reversed in time
        # takes the torques it took (the arm has no friction), for :func:`replay`
        self._full = np.zeros((samples, 6))
        self.m = 0
        self.clear = True
        self._last = np.zeros(3)        # the newest clear sample, kept or not
        self._have_last = False

    def restart(self, q: FloatArray, qd: FloatArray | None = None) -> None:
        """A new path from q (the posture a reset homed to, at rest unless qd says)."""
        self.n = 0
        self.m = 0
        self.clear = True
        self._have_last = False
        self.add(q, np.zeros(3) if qd is None else qd)

    def is_clear(self, q: FloatArray) -> bool:
        return (clearance_at(self._model, self._arena, q) >= self.margin
                and limit_clearance(self._model, q) >= LIMIT_MARGIN)

    def add(self, q: FloatArray, qd: FloatArray | None = None) -> None:
        if not self.clear:
            return
        if not self.is_clear(q):
            self.clear = False
            if self._have_last:
                self._keep(self._last)
            return
        if qd is None or self.m < 0 or self.m == len(self._full):
            self.m = -1                 # no motion to replay: a sample without speed, or full
        else:
            self._full[self.m, :3] = q
            self._full[self.m, 3:] = qd
            self.m += 1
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

    def motion(self) -> FloatArray | None:
        """Every sample's (q, qd) since the restart, if all were kept and all clear."""
        return self._full[:self.m].copy() if self.clear and self.m > 1 else None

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
    kind: str = "retrace"       # or FOLDED, PLANNED: the path's lines would take too much torque
    note: str = ""              # why no other way was found either, for the failure's line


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
    if off < 0 and (clearance_at(model, arena, q) <= 0.0 or limit_clearance(model, q) < 0.0):
        # a posture no arm with solid obstacles and hard limits is in (the core's bare arm,
        # whose obstacles and limits are events only, went through one): straight back to the
        # last clear sample, through what it went through; the rest keeps the margin
        off = len(pts) - 1
        best = segment_clearance(model, arena, q, pts[off], CHECK_STEP, scratch)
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

    def fits(a: FloatArray, b: FloatArray, bound: float = hold) -> float:
        """The line's clearance if it keeps the margin and the hold bound, else -inf."""
        c = segment_clearance(model, arena, a, b, CHECK_STEP, scratch)
        if c < margin or line_hold_torque(model, a, b, CHECK_STEP, payload, scratch) > bound:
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
        # nor folded: a way planned through the postures the arm can be held in, at a lower
        # hold bound first (more of the limit left to move it with, so a faster way)
        for share in PLANNED_HOLD:
            bound = share * hold
            way = holdable_way(model, arena, head[-1], start, margin, payload, bound,
                               functools.partial(fits, bound=bound))
            if way is not None:
                legs = [*head[:-1], *way]
                cs = [fits(a, b, bound) for a, b in itertools.pairwise(way)]
                return Retrace(np.array(legs), min(cs), best, kind=PLANNED)
        return Retrace(np.array(ways), worst, best,
                       note=unholdable_note(model, head[-1], payload, hold))
    return Retrace(np.array(ways), worst, best)


class Replay:
    """The recorded motion reversed in time, as a reference: q(T - t), -qd(T - t), qdd(T - t),
    one sample per ``dt`` (the interface of :class:`Profile`)."""

    def __init__(self, motion: FloatArray, dt: float) -> None:
        back = motion[::-1]
        self._q = back[:, :3]
        self._qd = -back[:, 3:]
        acc = np.zeros_like(self._qd)
        acc[:-1] = (self._qd[1:] - self._qd[:-1]) / dt
        self._qdd = acc
        self._dt = dt
        self.duration = (len(back) - 1) * dt
        self.waypoints = self._q[[0, -1]]
        self.why = ""

    def at(self, t: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        k = min(len(self._q) - 1, max(0, round(t / self._dt)))
        if k == len(self._q) - 1:
            z = np.zeros(3)
            return self._q[k].copy(), z, z.copy()
        return self._q[k].copy(), self._qd[k].copy(), self._qdd[k].copy()

    def line_at(self, t: float) -> tuple[FloatArray, FloatArray]:
        q, _, _ = self.at(t)
        return q, q
