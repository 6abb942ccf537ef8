"""Distances against brute-force sampling, the swept contact check, the start pose, self contact."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from weightlift_ros.model.world import Arena, World
from weightlift_ros.sim.events import (
    EVENT_FIRST_OBSTACLE,
    EVENT_JOINT_LIMIT,
    EVENT_NONE,
    EVENT_SELF_CONTACT,
    event_name,
)
from weightlift_ros.sim.geometry import (
    contact_at,
    joint_points,
    limit_violated,
    link_polyline,
    seg_rect_d2,
    seg_seg_d2,
    step_event,
    sweep_resolution,
)

WORLD = World.load()
MODEL = WORLD.arm.packed()
ARENA = WORLD.arena
STRIPED = EVENT_FIRST_OBSTACLE + ARENA.names.index("striped_obstacle")
SUPPORT = EVENT_FIRST_OBSTACLE + ARENA.names.index("support_structure")


def _event(qa: list[float] | np.ndarray, qb: list[float] | np.ndarray, arena: Arena = ARENA) -> int:
    return int(step_event(MODEL, arena.packed(), np.asarray(qa, float), np.asarray(qb, float),
                          np.zeros(3)))


def _contact(q: list[float] | np.ndarray, arena: Arena = ARENA) -> int:
    return int(contact_at(MODEL, arena.packed(), np.asarray(q, float)))


# --- brute-force references -------------------------------------------------------------------
def _samples(a: np.ndarray, b: np.ndarray, n: int) -> np.ndarray:
    t = np.linspace(0.0, 1.0, n)[:, None]
    return a[None, :] + t * (b - a)[None, :]


def _brute_point_rect(p: np.ndarray, rect: tuple[float, float, float, float]) -> np.ndarray:
    x0, x1, y0, y1 = rect
    dx = np.maximum(np.maximum(x0 - p[:, 0], 0.0), p[:, 0] - x1)
    dy = np.maximum(np.maximum(y0 - p[:, 1], 0.0), p[:, 1] - y1)
    return np.hypot(dx, dy)


coord = st.floats(-3.0, 3.0, allow_nan=False)
N = 4001


@settings(max_examples=300, deadline=None)
@given(ax=coord, ay=coord, bx=coord, by=coord, x0=coord, y0=coord,
       w=st.floats(0.01, 2.0), h=st.floats(0.01, 2.0))
def test_seg_rect_distance_matches_sampling(ax: float, ay: float, bx: float, by: float,
                                            x0: float, y0: float, w: float, h: float) -> None:
    a, b = np.array([ax, ay]), np.array([bx, by])
    rect = (x0, x0 + w, y0, y0 + h)
    pts = _samples(a, b, N)
    brute = float(np.min(_brute_point_rect(pts, rect)))
    d = math.sqrt(seg_rect_d2(ax, ay, bx, by, *rect))
    spacing = float(np.hypot(*(b - a))) / (N - 1)
    # exact <= sampled, and sampled exceeds exact by at most half a sample spacing
    assert d <= brute + 1e-12
    assert brute <= d + spacing / 2 + 1e-12


@settings(max_examples=300, deadline=None)
@given(ax=coord, ay=coord, bx=coord, by=coord, cx=coord, cy=coord, dx=coord, dy=coord)
def test_seg_seg_distance_matches_sampling(ax: float, ay: float, bx: float, by: float,
                                           cx: float, cy: float, dx: float, dy: float) -> None:
    a, b, c, e = np.array([ax, ay]), np.array([bx, by]), np.array([cx, cy]), np.array([dx, dy])
    p = _samples(a, b, N)
    # exact distance from each sample to cd by clamped projection
    cd = e - c
    ll = float(cd @ cd)
    t = np.clip(((p - c) @ cd) / ll, 0.0, 1.0) if ll > 0 else np.zeros(N)
    brute = float(np.min(np.hypot(*(c[None, :] + t[:, None] * cd[None, :] - p).T)))
    d = math.sqrt(seg_seg_d2(ax, ay, bx, by, cx, cy, dx, dy))
    spacing = float(np.hypot(*(b - a))) / (N - 1)
    assert d <= brute + 1e-12
    assert brute <= d + spacing / 2 + 1e-12


def test_distance_special_cases() -> None:
    # crossing segments, touching at an end, parallel, inside a rectangle, degenerate segments;
    # as floats, the one signature the arm's geometry has (integers would compile another)
    def seg_seg(*v: float) -> float:
        return float(seg_seg_d2(*map(float, v)))

    def seg_rect(*v: float) -> float:
        return float(seg_rect_d2(*map(float, v)))

    assert seg_seg(-1, 0, 1, 0, 0, -1, 0, 1) == 0.0
    assert seg_seg(0, 0, 1, 0, 1, 0, 2, 5) == 0.0
    assert seg_seg(0, 0, 1, 0, 0, 2, 1, 2) == pytest.approx(4.0)
    assert seg_seg(0, 0, 0, 0, 3, 4, 3, 4) == pytest.approx(25.0)
    assert seg_rect(0.1, 0.1, 0.2, 0.2, 0, 1, 0, 1) == 0.0           # wholly inside
    assert seg_rect(-1, 0.5, 2, 0.5, 0, 1, 0, 1) == 0.0              # through, no end inside
    assert seg_rect(-1, 2, 2, 2, 0, 1, 0, 1) == pytest.approx(1.0)   # above, parallel
    assert seg_rect(2, 3, 2, 3, 0, 1, 0, 1) == pytest.approx(5.0)    # a point off a corner


# --- the arena -----------------------------------------------------------------------------------
def test_start_pose_touches_nothing() -> None:
    start = np.array(WORLD.task.start)
    assert _contact(start) == EVENT_NONE
    assert not limit_violated(MODEL, start)
    assert _event(start, start) == EVENT_NONE
    # clearances from the stated geometry: the hanging arm is 1 m from the post's left face
    pts = link_polyline(MODEL, start)
    np.testing.assert_allclose(pts[-1], [0.0, -3.0], atol=1e-12)
    for rect in ARENA.rects:
        d = math.sqrt(min(seg_rect_d2(pts[i, 0], pts[i, 1], pts[i + 1, 0], pts[i + 1, 1], *rect)
                          for i in range(3)))
        assert d > ARENA.link_radius + 0.5


def test_goal_and_via_point_touch_nothing() -> None:
    assert _contact(list(WORLD.task.goal)) == EVENT_NONE
    assert _contact(list(WORLD.program.via_point)) == EVENT_NONE


def test_joint_points_follow_the_angle_convention() -> None:
    # a link at absolute angle phi points along (sin phi, -cos phi)
    q = np.array([math.pi / 2, -math.pi / 2, math.pi / 2])
    np.testing.assert_allclose(joint_points(MODEL, q), (1.0, 0.0, 1.0, -1.0, 2.0, -1.0), atol=1e-12)


def test_contact_names_each_obstacle() -> None:
    # straight out to the left at shoulder height: the tip (-3, 0) is inside the striped obstacle
    assert _contact([-math.pi / 2, 0, 0]) == STRIPED
    # link 1 up, links 2 and 3 folded down to the right: the tip 2 cm above the post's top
    assert _contact([math.radians(-180), math.radians(-122), math.radians(-40)]) == SUPPORT
    assert event_name(STRIPED, ARENA.names) == "contact:striped_obstacle"
    assert event_name(SUPPORT, ARENA.names) == "contact:support_structure"


def test_capsule_radius_is_the_contact_margin() -> None:
    # the hanging arm's tip at (0, -3): a rectangle whose top is 0.04 below it touches a 0.05 capsule
    arena = Arena(("floor",), ((-1.0, 1.0, -4.0, -3.04),), link_radius=0.05, self_contact=False)
    assert _contact([0, 0, 0], arena) == EVENT_FIRST_OBSTACLE
    assert _contact([0, 0, 0], replace(arena, link_radius=0.03)) == EVENT_NONE
    assert _contact([0, 0, 0], replace(arena, link_radius=0.0)) == EVENT_NONE


# --- self contact --------------------------------------------------------------------------------
def test_self_contact_links_1_and_3() -> None:
    # link 2 folded up to 140 deg, link 3 back across link 1
    q = [0.0, math.radians(140), math.radians(140)]
    assert _contact(q) == EVENT_SELF_CONTACT
    assert _contact(q, replace(ARENA, self_contact=False)) == EVENT_NONE
    # folded, link 3 pointing up and right: at least 0.3 m from link 1
    pts = joint_points(MODEL, np.array([0.0, math.radians(140), math.radians(60)]))
    assert min(pts[2], pts[4]) > 0.3
    assert _contact([0.0, math.radians(140), math.radians(60)]) == EVENT_NONE


def test_self_contact_by_capsule_margin() -> None:
    # segments 0.08 apart: two 0.05 capsules overlap, two 0.03 capsules do not
    q = np.array([0.0, math.radians(140), math.radians(60)])
    for q3 in np.linspace(math.radians(60), math.radians(140), 8001):
        q[2] = q3
        x1, y1, x2, y2, x3, y3 = joint_points(MODEL, q)
        if math.sqrt(seg_seg_d2(0.0, 0.0, x1, y1, x2, y2, x3, y3)) < 0.08:
            break
    assert _contact(q) == EVENT_SELF_CONTACT
    assert _contact(q, replace(ARENA, link_radius=0.03)) == EVENT_NONE


def test_links_next_to_each_other_are_not_self_contact() -> None:
    # links 1-2 and 2-3 share a joint; only 1 and 3 count. Straight arm: no contact.
    assert _contact([0.3, 0.0, 0.0]) == EVENT_NONE


# --- joint limits --------------------------------------------------------------------------------
def test_joint_limits() -> None:
    lim = math.radians(150)
    assert not limit_violated(MODEL, np.array([10.0, lim, -lim]))       # shoulder unlimited
    assert limit_violated(MODEL, np.array([0.0, lim + 1e-9, 0.0]))
    assert limit_violated(MODEL, np.array([0.0, 0.0, -lim - 1e-9]))
    assert _event([0, 0, 0], [0, lim + 0.01, 0]) == EVENT_JOINT_LIMIT


# --- the swept check -----------------------------------------------------------------------------
def test_swept_check_catches_a_jump_through_the_striped_obstacle() -> None:
    """The straight arm swings from below the striped obstacle to above it in one step (40 deg in
    1 ms would be 700 rad/s): neither end touches it, the sweep must."""
    below = [math.radians(-70), 0.0, 0.0]
    above = [math.radians(-110), 0.0, 0.0]
    assert _contact(below) == EVENT_NONE
    assert _contact(above) == EVENT_NONE
    assert _event(below, above) == STRIPED
    assert _event(above, below) == STRIPED


def test_swept_check_catches_link_3_passing_through_link_1() -> None:
    """Link 3 swings about the wrist across link 1 in one step: find the band of q3 in which they
    touch, then jump from just before it to just after it. Within the +-150 deg limits link 3 can
    enter that band but never leave it on the far side (at q3 = 180 deg its tip is on the elbow;
    a random search over limited pairs found no clear-to-clear crossing), so the arm here has its
    limits off - the sweep is the same code."""
    free = replace(WORLD.arm, limited_joints=(False, False, False)).packed()
    arena = replace(ARENA, names=(), rects=()).packed()

    def touching(q3: float) -> bool:
        return int(contact_at(free, arena, np.array([0.0, q2, q3]))) == EVENT_SELF_CONTACT

    q2 = math.radians(150)
    q3s = np.linspace(0.0, 2 * math.pi, 3601)
    idx = np.flatnonzero([touching(q3) for q3 in q3s])
    assert idx.size > 0 and np.all(np.diff(idx) == 1)       # one contiguous band inside (0, 2 pi)
    assert 0 < idx[0] and idx[-1] < len(q3s) - 1
    qa = np.array([0.0, q2, q3s[idx[0] - 5]])
    qb = np.array([0.0, q2, q3s[idx[-1] + 5]])
    assert not touching(qa[2]) and not touching(qb[2])
    assert qb[2] - qa[2] > 1.0
    assert step_event(free, arena, qa, qb, np.zeros(3)) == EVENT_SELF_CONTACT
    assert step_event(free, arena, qb, qa, np.zeros(3)) == EVENT_SELF_CONTACT


def test_swept_check_catches_a_thin_wall() -> None:
    # a wall 1 cm thick in front of the hanging tip; segments (radius 0) and a 0.3 rad jump
    arena = Arena(("wall",), ((0.5, 0.51, -3.5, -2.0),), link_radius=0.0, self_contact=False)
    assert sweep_resolution(arena.packed()) == pytest.approx(0.01)
    assert _contact([0, 0, 0], arena) == EVENT_NONE
    assert _contact([0.3, 0, 0], arena) == EVENT_NONE
    assert _event([0, 0, 0], [0.3, 0, 0], arena) == EVENT_FIRST_OBSTACLE


def _deep_reference(qa: np.ndarray, qb: np.ndarray, arena: Arena) -> bool:
    """Dense sampling of the straight joint-space path: does any configuration on it put a link
    segment into an obstacle deeper than the stated resolution's guarantee (res/2 - radius), or
    make links 1 and 3 cross? Independent of the code under test (its own kinematics)."""
    r = arena.link_radius
    sides = [min(x1 - x0, y1 - y0) + 2 * r for x0, x1, y0, y1 in arena.rects]
    res = min(sides + ([2 * r] if arena.self_contact and r > 0 else []))
    depth = res / 2 - r
    f = np.linspace(0.0, 1.0, 1001)[:, None]
    phi = np.cumsum(qa[None, :] + f * (qb - qa)[None, :], axis=1)          # (n, 3) link angles
    ux, uy = np.sin(phi), -np.cos(phi)
    jx = np.hstack([np.zeros((len(f), 1)), np.cumsum(ux, axis=1)])         # shoulder..tip
    jy = np.hstack([np.zeros((len(f), 1)), np.cumsum(uy, axis=1)])
    s = np.linspace(0.0, 1.0, 101)
    px = (jx[:, :3, None] + s * ux[:, :, None]).reshape(len(f), -1)
    py = (jy[:, :3, None] + s * uy[:, :, None]).reshape(len(f), -1)
    for x0, x1, y0, y1 in arena.rects:
        if np.any((px > x0 + depth) & (px < x1 - depth) & (py > y0 + depth) & (py < y1 - depth)):
            return True
    if arena.self_contact:
        def orient(ax: np.ndarray, ay: np.ndarray, bx: np.ndarray, by: np.ndarray, cx: np.ndarray,
                   cy: np.ndarray) -> np.ndarray:
            return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
        z = np.zeros(len(f))
        o1 = orient(z, z, jx[:, 1], jy[:, 1], jx[:, 2], jy[:, 2])
        o2 = orient(z, z, jx[:, 1], jy[:, 1], jx[:, 3], jy[:, 3])
        o3 = orient(jx[:, 2], jy[:, 2], jx[:, 3], jy[:, 3], z, z)
        o4 = orient(jx[:, 2], jy[:, 2], jx[:, 3], jy[:, 3], jx[:, 1], jy[:, 1])
        if np.any((o1 * o2 < 0) & (o3 * o4 < 0)):
            return True
    return False


angle = st.floats(-math.pi, math.pi, allow_nan=False)
inner = st.floats(-2.5, 2.5, allow_nan=False)
jump = st.floats(-1.5, 1.5, allow_nan=False)


@pytest.mark.parametrize("self_contact", [True, False])
@settings(max_examples=150, deadline=None)
@given(q1=angle, q2=inner, q3=inner, d1=jump, d2=jump, d3=jump)
def test_swept_check_misses_no_deep_contact(self_contact: bool, q1: float, q2: float, q3: float,
                                            d1: float, d2: float, d3: float) -> None:
    """Property: for a step that starts clear (the previous step checked its start), any
    configuration on the way that reaches deeper than the stated resolution allows is reported."""
    arena = replace(ARENA, self_contact=self_contact)
    qa = np.array([q1, q2, q3])
    qb = np.clip(qa + np.array([d1, d2, d3]), -2.6, 2.6)
    qb[0] = q1 + d1
    if _contact(qa, arena) != EVENT_NONE:
        return
    if _deep_reference(qa, qb, arena):
        assert _event(qa, qb, arena) != EVENT_NONE
