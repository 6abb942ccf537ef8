"""Where the arm is, and what it touches (SPEC §2).

Links are capsules: segments inflated by ``arena.link_radius``. Obstacles are axis-aligned
rectangles. A step is checked as swept motion, not only at its end: the largest distance any point
of the arm can travel between two configurations is bounded by sum_i l_i |dphi_i| (phi the absolute
link angles, chord <= arc), and the step is subdivided (linear in joint space) until that bound is
below the thinnest feature (the smallest rectangle side plus a capsule diameter, or two capsule
radii for link 1 against link 3). A full crossing of any obstacle therefore lands at least one
checked configuration inside it; only a graze shallower than half that resolution can go unseen.
"""

from __future__ import annotations

import math

import numpy as np

from weightlift_ros.jit import leaf
from weightlift_ros.model.units import FloatArray
from weightlift_ros.model.world import P_L1, P_L2, P_L3, P_LIM1, P_LIM2, P_LIM3, P_QLIM
from weightlift_ros.sim.events import EVENT_FIRST_OBSTACLE, EVENT_JOINT_LIMIT, EVENT_NONE, EVENT_SELF_CONTACT


@leaf
def link_sincos(q: FloatArray) -> tuple[float, float, float, float, float, float]:
    """(sin, cos) of each link's absolute angle phi_1 = q1, phi_2 = phi_1 + q2, phi_3 = phi_2 + q3.

    These six are a step's only transcendental work. The compiled trial computes them once per
    configuration and hands them to both the dynamics and the contact test (the ``*_sc`` forms);
    the array forms compute them here, so both paths evaluate the same expressions."""
    p1 = q[0]
    p2 = p1 + q[1]
    p3 = p2 + q[2]
    return math.sin(p1), math.cos(p1), math.sin(p2), math.cos(p2), math.sin(p3), math.cos(p3)


@leaf
def joint_points_sc(model: FloatArray, s1: float, c1: float, s2: float, c2: float, s3: float,
                    c3: float) -> tuple[float, float, float, float, float, float]:
    """(elbow, wrist, tip) positions from :func:`link_sincos`; the shoulder is the origin."""
    x1 = model[P_L1] * s1
    y1 = -model[P_L1] * c1
    x2 = x1 + model[P_L2] * s2
    y2 = y1 - model[P_L2] * c2
    x3 = x2 + model[P_L3] * s3
    y3 = y2 - model[P_L3] * c3
    return x1, y1, x2, y2, x3, y3


@leaf
def joint_points(model: FloatArray, q: FloatArray) -> tuple[float, float, float, float, float, float]:
    """(elbow, wrist, tip) positions; the shoulder is the origin."""
    s1, c1, s2, c2, s3, c3 = link_sincos(q)
    return joint_points_sc(model, s1, c1, s2, c2, s3, c3)


@leaf
def _point_seg_d2(px: float, py: float, ax: float, ay: float, bx: float, by: float) -> float:
    dx = bx - ax
    dy = by - ay
    ll = dx * dx + dy * dy
    t = 0.0
    if ll > 0.0:
        t = ((px - ax) * dx + (py - ay) * dy) / ll
        t = min(1.0, max(0.0, t))
    ex = ax + t * dx - px
    ey = ay + t * dy - py
    return ex * ex + ey * ey


@leaf
def _orient(ax: float, ay: float, bx: float, by: float, cx: float, cy: float) -> float:
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)


@leaf
def _segments_cross(ax: float, ay: float, bx: float, by: float,
                    cx: float, cy: float, dx: float, dy: float) -> bool:
    o1 = _orient(ax, ay, bx, by, cx, cy)
    o2 = _orient(ax, ay, bx, by, dx, dy)
    o3 = _orient(cx, cy, dx, dy, ax, ay)
    o4 = _orient(cx, cy, dx, dy, bx, by)
    return ((o1 > 0.0) != (o2 > 0.0)) and ((o3 > 0.0) != (o4 > 0.0))


@leaf
def seg_seg_d2(ax: float, ay: float, bx: float, by: float,
               cx: float, cy: float, dx: float, dy: float) -> float:
    """Squared distance between segments ab and cd (0 when they cross)."""
    if _segments_cross(ax, ay, bx, by, cx, cy, dx, dy):
        return 0.0
    return min(min(_point_seg_d2(ax, ay, cx, cy, dx, dy), _point_seg_d2(bx, by, cx, cy, dx, dy)),
               min(_point_seg_d2(cx, cy, ax, ay, bx, by), _point_seg_d2(dx, dy, ax, ay, bx, by)))


@leaf
def _point_rect_d2(px: float, py: float, x0: float, x1: float, y0: float, y1: float) -> float:
    ex = max(max(x0 - px, 0.0), px - x1)
    ey = max(max(y0 - py, 0.0), py - y1)
    return ex * ex + ey * ey


@leaf
def seg_rect_d2(ax: float, ay: float, bx: float, by: float,
                x0: float, x1: float, y0: float, y1: float) -> float:
    """Squared distance between segment ab and the rectangle [x0,x1]x[y0,y1] (0 when they meet)."""
    da = _point_rect_d2(ax, ay, x0, x1, y0, y1)
    db = _point_rect_d2(bx, by, x0, x1, y0, y1)
    if da == 0.0 or db == 0.0:
        return 0.0
    # the segment passes through the rectangle iff it crosses one of its diagonals
    if _segments_cross(ax, ay, bx, by, x0, y0, x1, y1) or _segments_cross(ax, ay, bx, by, x0, y1, x1, y0):
        return 0.0
    d = min(da, db)
    d = min(d, _point_seg_d2(x0, y0, ax, ay, bx, by))
    d = min(d, _point_seg_d2(x1, y0, ax, ay, bx, by))
    d = min(d, _point_seg_d2(x0, y1, ax, ay, bx, by))
    d = min(d, _point_seg_d2(x1, y1, ax, ay, bx, by))
    return d


# Bounding-box early-outs skip a distance test only when the boxes are farther apart than the
# contact distance plus this margin, so rounding in the exact test can never have said "contact":
# the early-outs change the speed, never an outcome.
_EARLY_OUT_MARGIN = 1e-9


@leaf
def _boxes_apart(alx: float, ahx: float, aly: float, ahy: float,
                 blx: float, bhx: float, bly: float, bhy: float, gap: float) -> bool:
    """Boxes [alx,ahx]x[aly,ahy] and [blx,bhx]x[bly,bhy] are more than ``gap`` apart along x or y."""
    return alx > bhx + gap or blx > ahx + gap or aly > bhy + gap or bly > ahy + gap


@leaf
def _seg_near_rect(ax: float, ay: float, bx: float, by: float,
                   x0: float, x1: float, y0: float, y1: float, r: float, gap: float) -> bool:
    """Segment ab comes within r of the rectangle (seg_rect_d2 <= r^2)."""
    if _boxes_apart(min(ax, bx), max(ax, bx), min(ay, by), max(ay, by), x0, x1, y0, y1, gap):
        return False
    return seg_rect_d2(ax, ay, bx, by, x0, x1, y0, y1) <= r * r


@leaf
def contact_sc(model: FloatArray, arena: FloatArray, s1: float, c1: float, s2: float, c2: float,
               s3: float, c3: float) -> int:
    """:func:`contact_at` for a configuration given by :func:`link_sincos`."""
    r = arena[0, 0]
    x1, y1, x2, y2, x3, y3 = joint_points_sc(model, s1, c1, s2, c2, s3, c3)
    n = int(arena[0, 2])
    gap = r + _EARLY_OUT_MARGIN
    # the whole arm's box first: in most configurations it is clear of every obstacle
    lx = min(0.0, min(x1, min(x2, x3)))
    hx = max(0.0, max(x1, max(x2, x3)))
    ly = min(0.0, min(y1, min(y2, y3)))
    hy = max(0.0, max(y1, max(y2, y3)))
    for j in range(n):
        bx0 = arena[1 + j, 0]
        bx1 = arena[1 + j, 1]
        by0 = arena[1 + j, 2]
        by1 = arena[1 + j, 3]
        if _boxes_apart(lx, hx, ly, hy, bx0, bx1, by0, by1, gap):
            continue
        if (_seg_near_rect(0.0, 0.0, x1, y1, bx0, bx1, by0, by1, r, gap)
                or _seg_near_rect(x1, y1, x2, y2, bx0, bx1, by0, by1, r, gap)
                or _seg_near_rect(x2, y2, x3, y3, bx0, bx1, by0, by1, r, gap)):
            return EVENT_FIRST_OBSTACLE + j
    if arena[0, 1] != 0.0:
        if (not _boxes_apart(min(0.0, x1), max(0.0, x1), min(0.0, y1), max(0.0, y1),
                             min(x2, x3), max(x2, x3), min(y2, y3), max(y2, y3),
                             2.0 * r + _EARLY_OUT_MARGIN)
                and seg_seg_d2(0.0, 0.0, x1, y1, x2, y2, x3, y3) <= 4.0 * (r * r)):
            return EVENT_SELF_CONTACT
    return EVENT_NONE


@leaf
def contact_at(model: FloatArray, arena: FloatArray, q: FloatArray) -> int:
    """The event code of the first contact in configuration q, or EVENT_NONE."""
    s1, c1, s2, c2, s3, c3 = link_sincos(q)
    return contact_sc(model, arena, s1, c1, s2, c2, s3, c3)


@leaf
def limit_violated(model: FloatArray, q: FloatArray) -> bool:
    lim = model[P_QLIM]
    return ((model[P_LIM1] != 0.0 and abs(q[0]) > lim)
            or (model[P_LIM2] != 0.0 and abs(q[1]) > lim)
            or (model[P_LIM3] != 0.0 and abs(q[2]) > lim))


@leaf
def sweep_resolution(arena: FloatArray) -> float:
    """The thinnest feature a swept check must not step over (m)."""
    r = arena[0, 0]
    res = math.inf
    for j in range(int(arena[0, 2])):
        side = min(arena[1 + j, 1] - arena[1 + j, 0], arena[1 + j, 3] - arena[1 + j, 2])
        res = min(res, side + 2.0 * r)
    if arena[0, 1] != 0.0 and r > 0.0:
        res = min(res, 2.0 * r)
    return res


@leaf
def step_event_sc(model: FloatArray, arena: FloatArray, res: float, qa: FloatArray, qb: FloatArray,
                  s1: float, c1: float, s2: float, c2: float, s3: float, c3: float,
                  scratch: FloatArray) -> int:
    """:func:`step_event` with the arena's :func:`sweep_resolution` and qb's :func:`link_sincos`
    computed by the caller (once per trial and once per step, in the compiled trial)."""
    if limit_violated(model, qb):
        return EVENT_JOINT_LIMIT
    d1 = qb[0] - qa[0]
    d2 = d1 + qb[1] - qa[1]
    d3 = d2 + qb[2] - qa[2]
    travel = model[P_L1] * abs(d1) + model[P_L2] * abs(d2) + model[P_L3] * abs(d3)
    n = 1
    if travel >= res:
        n = int(math.ceil(travel / res)) + 1  # noqa: RUF046 - numba types ceil as float
    for s in range(1, n):
        f = s / n
        scratch[0] = qa[0] + f * (qb[0] - qa[0])
        scratch[1] = qa[1] + f * (qb[1] - qa[1])
        scratch[2] = qa[2] + f * (qb[2] - qa[2])
        code = contact_at(model, arena, scratch)
        if code != EVENT_NONE:
            return code
    return contact_sc(model, arena, s1, c1, s2, c2, s3, c3)


@leaf
def step_event(model: FloatArray, arena: FloatArray, qa: FloatArray, qb: FloatArray,
               scratch: FloatArray) -> int:
    """The event of moving from qa to qb: joint limit at qb, else the first contact on the way."""
    s1, c1, s2, c2, s3, c3 = link_sincos(qb)
    return step_event_sc(model, arena, sweep_resolution(arena), qa, qb, s1, c1, s2, c2, s3, c3,
                         scratch)


@leaf
def _max4(al: tuple[float, float, float, float], be: tuple[float, float, float, float],
          t: float) -> float:
    return max(max(al[0] + be[0] * t, al[1] + be[1] * t), max(al[2] + be[2] * t, al[3] + be[3] * t))


@leaf
def _rect_depth(ax: float, ay: float, bx: float, by: float,
                x0: float, x1: float, y0: float, y1: float) -> float:
    """min over the segment ab of max(x0 - x, x - x1, y0 - y, y - y1): minus the depth of its
    deepest point inside the rectangle, for a segment that meets it. That max of four linear
    functions of the segment's parameter is convex and piecewise linear, so its minimum is at an
    end or where two of them cross."""
    dx = bx - ax
    dy = by - ay
    al = (x0 - ax, ax - x1, y0 - ay, ay - y1)     # f_k(t) = al[k] + be[k] t
    be = (-dx, dx, -dy, dy)
    best = min(_max4(al, be, 0.0), _max4(al, be, 1.0))
    for i in range(3):
        for j in range(i + 1, 4):
            if be[i] != be[j]:
                t = (al[j] - al[i]) / (be[i] - be[j])
                if 0.0 < t < 1.0:
                    best = min(best, _max4(al, be, t))
    return best


@leaf
def seg_rect_signed(ax: float, ay: float, bx: float, by: float,
                    x0: float, x1: float, y0: float, y1: float) -> float:
    """Signed distance between segment ab and the rectangle: their distance when apart, minus the
    depth of the segment's deepest point inside it when they meet."""
    d2 = seg_rect_d2(ax, ay, bx, by, x0, x1, y0, y1)
    if d2 > 0.0:
        return math.sqrt(d2)
    return _rect_depth(ax, ay, bx, by, x0, x1, y0, y1)


@leaf
def clearance_sc(model: FloatArray, arena: FloatArray, s1: float, c1: float, s2: float,
                 c2: float, s3: float, c3: float) -> float:
    """The arm's clearance (m) in the configuration given by :func:`link_sincos`: the smallest
    signed distance between a link's capsule and an obstacle, or between the capsules of links 1
    and 3 when self-contact counts (that one 0 minus two radii when their axes cross). Negative:
    a penetration that deep; :func:`contact_sc` says contact exactly where this is <= 0."""
    r = arena[0, 0]
    x1, y1, x2, y2, x3, y3 = joint_points_sc(model, s1, c1, s2, c2, s3, c3)
    best = math.inf
    for j in range(int(arena[0, 2])):
        bx0 = arena[1 + j, 0]
        bx1 = arena[1 + j, 1]
        by0 = arena[1 + j, 2]
        by1 = arena[1 + j, 3]
        best = min(best, seg_rect_signed(0.0, 0.0, x1, y1, bx0, bx1, by0, by1) - r)
        best = min(best, seg_rect_signed(x1, y1, x2, y2, bx0, bx1, by0, by1) - r)
        best = min(best, seg_rect_signed(x2, y2, x3, y3, bx0, bx1, by0, by1) - r)
    if arena[0, 1] != 0.0:
        best = min(best, math.sqrt(seg_seg_d2(0.0, 0.0, x1, y1, x2, y2, x3, y3)) - 2.0 * r)
    return best


@leaf
def clearance_at(model: FloatArray, arena: FloatArray, q: FloatArray) -> float:
    """:func:`clearance_sc` of configuration q."""
    s1, c1, s2, c2, s3, c3 = link_sincos(q)
    return clearance_sc(model, arena, s1, c1, s2, c2, s3, c3)


@leaf
def limit_clearance(model: FloatArray, q: FloatArray) -> float:
    """rad from the nearest joint limit (negative: past it); inf for an arm without limits."""
    lim = model[P_QLIM]
    best = math.inf
    if model[P_LIM1] != 0.0:
        best = min(best, lim - abs(q[0]))
    if model[P_LIM2] != 0.0:
        best = min(best, lim - abs(q[1]))
    if model[P_LIM3] != 0.0:
        best = min(best, lim - abs(q[2]))
    return best


@leaf
def travel_bound(model: FloatArray, qa: FloatArray, qb: FloatArray) -> float:
    """The farthest any point of the arm moves from qa to qb along the joint-space line (m):
    sum_i l_i |dphi_i| (module docstring)."""
    d1 = qb[0] - qa[0]
    d2 = d1 + qb[1] - qa[1]
    d3 = d2 + qb[2] - qa[2]
    return model[P_L1] * abs(d1) + model[P_L2] * abs(d2) + model[P_L3] * abs(d3)


@leaf
def segment_clearance(model: FloatArray, arena: FloatArray, qa: FloatArray, qb: FloatArray,
                      step: float, scratch: FloatArray) -> float:
    """A lower bound on the clearance along the joint-space line from qa to qb: the smallest
    :func:`clearance_at` of configurations no more than ``step`` m of travel apart, less
    ``step``. Clearance changes no faster than the points of the arm move, and two links' points
    together by at most twice the travel bound, so between two checked configurations it is at
    most ``step`` below the smaller of theirs."""
    n = max(1, int(math.ceil(travel_bound(model, qa, qb) / step)))  # noqa: RUF046
    best = math.inf
    for s in range(n + 1):
        f = s / n
        scratch[0] = qa[0] + f * (qb[0] - qa[0])
        scratch[1] = qa[1] + f * (qb[1] - qa[1])
        scratch[2] = qa[2] + f * (qb[2] - qa[2])
        best = min(best, clearance_at(model, arena, scratch))
    return best - step


def link_polyline(model: FloatArray, q: FloatArray) -> FloatArray:
    """(4, 2) points: shoulder, elbow, wrist, tip - for plots and markers."""
    x1, y1, x2, y2, x3, y3 = joint_points(model, np.asarray(q, dtype=np.float64))
    return np.array([[0.0, 0.0], [x1, y1], [x2, y2], [x3, y3]])
