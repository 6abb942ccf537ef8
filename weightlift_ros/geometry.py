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

from .jit import njit
from .model import (
    EVENT_FIRST_OBSTACLE,
    EVENT_JOINT_LIMIT,
    EVENT_NONE,
    EVENT_SELF_CONTACT,
    P_L1,
    P_L2,
    P_L3,
    P_LIM1,
    P_LIM2,
    P_LIM3,
    P_QLIM,
    FloatArray,
)


@njit
def joint_points(model: FloatArray, q: FloatArray) -> tuple[float, float, float, float, float, float]:
    """(elbow, wrist, tip) positions; the shoulder is the origin."""
    p1 = q[0]
    p2 = p1 + q[1]
    p3 = p2 + q[2]
    x1 = model[P_L1] * math.sin(p1)
    y1 = -model[P_L1] * math.cos(p1)
    x2 = x1 + model[P_L2] * math.sin(p2)
    y2 = y1 - model[P_L2] * math.cos(p2)
    x3 = x2 + model[P_L3] * math.sin(p3)
    y3 = y2 - model[P_L3] * math.cos(p3)
    return x1, y1, x2, y2, x3, y3


@njit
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


@njit
def _orient(ax: float, ay: float, bx: float, by: float, cx: float, cy: float) -> float:
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)


@njit
def _segments_cross(ax: float, ay: float, bx: float, by: float,
                    cx: float, cy: float, dx: float, dy: float) -> bool:
    o1 = _orient(ax, ay, bx, by, cx, cy)
    o2 = _orient(ax, ay, bx, by, dx, dy)
    o3 = _orient(cx, cy, dx, dy, ax, ay)
    o4 = _orient(cx, cy, dx, dy, bx, by)
    return ((o1 > 0.0) != (o2 > 0.0)) and ((o3 > 0.0) != (o4 > 0.0))


@njit
def seg_seg_d2(ax: float, ay: float, bx: float, by: float,
               cx: float, cy: float, dx: float, dy: float) -> float:
    """Squared distance between segments ab and cd (0 when they cross)."""
    if _segments_cross(ax, ay, bx, by, cx, cy, dx, dy):
        return 0.0
    return min(min(_point_seg_d2(ax, ay, cx, cy, dx, dy), _point_seg_d2(bx, by, cx, cy, dx, dy)),
               min(_point_seg_d2(cx, cy, ax, ay, bx, by), _point_seg_d2(dx, dy, ax, ay, bx, by)))


@njit
def _point_rect_d2(px: float, py: float, x0: float, x1: float, y0: float, y1: float) -> float:
    ex = max(max(x0 - px, 0.0), px - x1)
    ey = max(max(y0 - py, 0.0), py - y1)
    return ex * ex + ey * ey


@njit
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


@njit
def contact_at(model: FloatArray, arena: FloatArray, q: FloatArray) -> int:
    """The event code of the first contact in configuration q, or EVENT_NONE."""
    r = arena[0, 0]
    x1, y1, x2, y2, x3, y3 = joint_points(model, q)
    n = int(arena[0, 2])
    r2 = r * r
    for j in range(n):
        bx0 = arena[1 + j, 0]
        bx1 = arena[1 + j, 1]
        by0 = arena[1 + j, 2]
        by1 = arena[1 + j, 3]
        if (seg_rect_d2(0.0, 0.0, x1, y1, bx0, bx1, by0, by1) <= r2
                or seg_rect_d2(x1, y1, x2, y2, bx0, bx1, by0, by1) <= r2
                or seg_rect_d2(x2, y2, x3, y3, bx0, bx1, by0, by1) <= r2):
            return EVENT_FIRST_OBSTACLE + j
    if arena[0, 1] != 0.0:
        if seg_seg_d2(0.0, 0.0, x1, y1, x2, y2, x3, y3) <= 4.0 * r2:
            return EVENT_SELF_CONTACT
    return EVENT_NONE


@njit
def limit_violated(model: FloatArray, q: FloatArray) -> bool:
    lim = model[P_QLIM]
    return ((model[P_LIM1] != 0.0 and abs(q[0]) > lim)
            or (model[P_LIM2] != 0.0 and abs(q[1]) > lim)
            or (model[P_LIM3] != 0.0 and abs(q[2]) > lim))


@njit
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


@njit
def step_event(model: FloatArray, arena: FloatArray, qa: FloatArray, qb: FloatArray,
               scratch: FloatArray) -> int:
    """The event of moving from qa to qb: joint limit at qb, else the first contact on the way."""
    if limit_violated(model, qb):
        return EVENT_JOINT_LIMIT
    d1 = qb[0] - qa[0]
    d2 = d1 + qb[1] - qa[1]
    d3 = d2 + qb[2] - qa[2]
    travel = model[P_L1] * abs(d1) + model[P_L2] * abs(d2) + model[P_L3] * abs(d3)
    res = sweep_resolution(arena)
    n = 1
    if travel >= res:
        n = int(math.ceil(travel / res)) + 1
    for s in range(1, n):
        f = s / n
        scratch[0] = qa[0] + f * (qb[0] - qa[0])
        scratch[1] = qa[1] + f * (qb[1] - qa[1])
        scratch[2] = qa[2] + f * (qb[2] - qa[2])
        code = contact_at(model, arena, scratch)
        if code != EVENT_NONE:
            return code
    return contact_at(model, arena, qb)


def link_polyline(model: FloatArray, q: FloatArray) -> FloatArray:
    """(4, 2) points: shoulder, elbow, wrist, tip - for plots and markers."""
    x1, y1, x2, y2, x3, y3 = joint_points(model, np.asarray(q, dtype=np.float64))
    return np.array([[0.0, 0.0], [x1, y1], [x2, y2], [x3, y3]])
