"""``/arm/markers``: the arm, its payload, the goal posture and the arena as one
visualization_msgs/MarkerArray, drawn from the geometry the contact checks use (``world.arm`` for
the joint points, ``world.arena`` for the link radius and the obstacles), in the REP-103 ``world``
frame through the one mapping of :mod:`weightlift_ros.rosio.frames` (the URDF's frame). The
simulator draws its live state with it and ``replay`` the recorded one, so both pictures are the
same."""

from __future__ import annotations

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point
from visualization_msgs.msg import Marker, MarkerArray

from weightlift_ros.model.world import World
from weightlift_ros.rosio import contract
from weightlift_ros.rosio.frames import to_world
from weightlift_ros.rosio.urdf import (
    ARENA_DEPTH,
    ARENA_RGBA,
    GOAL_RGBA,
    GOAL_WIDTH,
    LINK_RGBA,
    PAYLOAD_RGBA,
    payload_diameter,
)
from weightlift_ros.sim.geometry import joint_points

FRAME = contract.WORLD_FRAME


def time_msg(stamp_ns: int) -> Time:
    return Time(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000)


class ArmMarkers:
    """One MarkerArray, built once; :meth:`message` moves the arm and payload and restamps it."""

    def __init__(self, world: World) -> None:
        self._packed = world.arm.packed()
        arena = world.arena
        arm = Marker(ns="arm", id=0, type=Marker.LINE_STRIP, action=Marker.ADD)
        arm.scale.x = 2 * arena.link_radius
        arm.color.r, arm.color.g, arm.color.b, arm.color.a = LINK_RGBA
        arm.points = [Point() for _ in range(4)]
        payload = Marker(ns="payload", id=1, type=Marker.SPHERE, action=Marker.ADD)
        payload.color.r, payload.color.g, payload.color.b, payload.color.a = PAYLOAD_RGBA
        payload.pose.orientation.w = 1.0
        goal = Marker(ns="goal", id=2, type=Marker.LINE_STRIP, action=Marker.ADD)
        goal.scale.x = GOAL_WIDTH
        goal.color.r, goal.color.g, goal.color.b, goal.color.a = GOAL_RGBA
        goal.points = self.points(np.array(world.task.goal))
        self._arm, self._payload = arm, payload
        self.array = MarkerArray(markers=[arm, payload, goal])
        for i, (name, (x0, x1, y0, y1)) in enumerate(zip(arena.names, arena.rects, strict=True)):
            m = Marker(ns="arena", id=10 + i, type=Marker.CUBE, action=Marker.ADD, text=name)
            m.pose.position.x, m.pose.position.y, m.pose.position.z = to_world((x0 + x1) / 2,
                                                                               (y0 + y1) / 2)
            m.pose.orientation.w = 1.0
            # the rectangle's sides in world; the axis across the plane gets the drawn depth
            m.scale.x, m.scale.y, m.scale.z = (s or ARENA_DEPTH for s in to_world(x1 - x0, y1 - y0))
            m.color.r, m.color.g, m.color.b, m.color.a = ARENA_RGBA
            self.array.markers.append(m)
        for m in self.array.markers:
            m.header.frame_id = FRAME

    def points(self, q: np.ndarray) -> list[Point]:
        """Shoulder, elbow, wrist and tip at configuration ``q``."""
        x1, y1, x2, y2, x3, y3 = joint_points(self._packed, q)
        return [Point(x=p[0], y=p[1], z=p[2]) for p in (
            to_world(x, y) for x, y in ((0.0, 0.0), (x1, y1), (x2, y2), (x3, y3)))]

    def message(self, q: np.ndarray, payload: float, stamp_ns: int) -> MarkerArray:
        self._arm.points = self.points(q)
        tip = self._arm.points[3]
        p = self._payload
        p.pose.position.x, p.pose.position.y, p.pose.position.z = tip.x, tip.y, tip.z
        p.scale.x = p.scale.y = p.scale.z = payload_diameter(payload)
        p.color.a = 1.0 if payload > 0 else 0.25     # an empty hand is drawn faintly
        stamp = time_msg(stamp_ns)
        for m in self.array.markers:
            m.header.stamp = stamp
        return self.array
