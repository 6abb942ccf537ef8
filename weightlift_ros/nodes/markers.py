"""``/arm/markers``: the arm, its payload, the goal posture and the arena as one
visualization_msgs/MarkerArray, drawn from the geometry the contact checks use (``world.arm`` for
the joint points, ``world.arena`` for the link radius and the obstacles), in the REP-103 ``world``
frame through the one mapping of :mod:`weightlift_ros.rosio.frames` (the URDF's frame). The
simulator draws its live state with it and ``replay`` the recorded one, so both pictures are the
same."""

from __future__ import annotations

import struct

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point
from rclpy.serialization import serialize_message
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
        self._template: tuple[float, bytearray, list[int], list[int]] | None = None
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

    def serialized(self, q: np.ndarray, payload: float, stamp_ns: int) -> bytes:
        """The CDR of :meth:`message` - rclpy serialises a MarkerArray in ~1 ms, ~30 times per
        trial bag - from a template rclpy serialised once for this payload, with the moving
        values (the arm's points, the payload's position, every header's stamp) written at the
        offsets where distinct sentinel values landed in it. Equal to rclpy's own bytes
        (test/test_bag_scene.py)."""
        if self._template is None or self._template[0] != payload:
            self._template = self._make_template(payload)
        _, buf, point_at, stamp_at = self._template
        values = [c for p in self.points(q) for c in (p.x, p.y, p.z)]
        values += values[-3:]                           # the payload sits at the tip
        for at, v in zip(point_at, values, strict=True):
            _DOUBLE.pack_into(buf, at, v)
        stamp = (stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000)
        for at in stamp_at:
            _STAMP.pack_into(buf, at, *stamp)
        return bytes(buf)

    def _make_template(self, payload: float) -> tuple[float, bytearray, list[int], list[int]]:
        msg = self.message(np.zeros(3), payload, _SENTINEL_STAMP[0] * 1_000_000_000 + _SENTINEL_STAMP[1])
        sentinels = [_SENTINEL + k for k in range(15)]
        for p, k in zip(self._arm.points, range(0, 12, 3), strict=True):
            p.x, p.y, p.z = sentinels[k:k + 3]
        pos = self._payload.pose.position
        pos.x, pos.y, pos.z = sentinels[12:]
        buf = bytearray(serialize_message(msg))

        def where(pattern: bytes) -> list[int]:
            at, out = buf.find(pattern), []
            while at >= 0:
                out.append(at)
                at = buf.find(pattern, at + 1)
            return out

        point_at = [where(_DOUBLE.pack(v)) for v in sentinels]
        stamp_at = where(_STAMP.pack(*_SENTINEL_STAMP))
        if any(len(a) != 1 for a in point_at) or len(stamp_at) != len(self.array.markers):
            raise RuntimeError("markers: a sentinel value is not where the template expects it")
        return payload, buf, [a[0] for a in point_at], stamp_at


# Values no marker holds otherwise (a point at 1e6 m, a stamp in 2106): where they land in the
# serialised template are the offsets of the fields that move.
_SENTINEL = 987654.0625
_SENTINEL_STAMP = (0x7E5A5A5A, 999_999_937)
_DOUBLE = struct.Struct("<d")
_STAMP = struct.Struct("<iI")
