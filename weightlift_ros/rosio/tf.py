"""TF of the arm from a robot description and joint positions - what ``robot_state_publisher``
publishes for a URDF and a ``/joint_states`` sample - serialised as tf2_msgs/TFMessage through
rosbags' typestore (tf2_msgs is not among the PyPI wheels).

The chain is read from the URDF text itself (the one a bag records), not rebuilt from the model:
so a bag's ``/tf`` always agrees with its own ``/robot_description``. Each joint's transform
from its parent link to its child link is the URDF's ``origin`` (xyz, rpy) followed by the joint's
rotation about its ``axis`` by the joint position (revolute and continuous joints); fixed joints
are the static transforms (``/tf_static``).
"""

from __future__ import annotations

import math
import struct
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from weightlift_ros.rosio.errors import BagError
from weightlift_ros.rosio.typestore import encode, typestore

TF_TYPE = "tf2_msgs/msg/TFMessage"
Quaternion = tuple[float, float, float, float]     # (x, y, z, w)
Vector = tuple[float, float, float]


def quaternion_multiply(a: Quaternion, b: Quaternion) -> Quaternion:
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz)


def rotate(q: Quaternion, v: Vector) -> Vector:
    """``v`` turned by the unit quaternion ``q``."""
    x, y, z, _ = quaternion_multiply(quaternion_multiply(q, (v[0], v[1], v[2], 0.0)),
                                     (-q[0], -q[1], -q[2], q[3]))
    return (x, y, z)


def axis_angle(axis: Vector, angle: float) -> Quaternion:
    s = math.sin(0.5 * angle)
    return (axis[0] * s, axis[1] * s, axis[2] * s, math.cos(0.5 * angle))


def rpy_quaternion(roll: float, pitch: float, yaw: float) -> Quaternion:
    """URDF's rpy: about fixed x, then y, then z."""
    q = axis_angle((1.0, 0.0, 0.0), roll)
    q = quaternion_multiply(axis_angle((0.0, 1.0, 0.0), pitch), q)
    return quaternion_multiply(axis_angle((0.0, 0.0, 1.0), yaw), q)


@dataclass(frozen=True)
class Transform:
    parent: str
    child: str
    translation: Vector
    rotation: Quaternion

    def then(self, other: Transform) -> Transform:
        """This transform followed by ``other`` (``other.parent`` is this one's child)."""
        t = rotate(self.rotation, other.translation)
        return Transform(self.parent, other.child,
                         (self.translation[0] + t[0], self.translation[1] + t[1],
                          self.translation[2] + t[2]),
                         quaternion_multiply(self.rotation, other.rotation))


@dataclass(frozen=True)
class UrdfJoint:
    name: str
    kind: str
    parent: str
    child: str
    xyz: Vector
    rotation: Quaternion        # of the origin's rpy
    axis: Vector


def _floats(text: str | None, what: str) -> Vector:
    try:
        x, y, z = (float(v) for v in (text or "0 0 0").split())
    except ValueError:
        raise BagError(f"robot description: {what} {text!r} is not three numbers") from None
    return (x, y, z)


@dataclass(frozen=True)
class Chain:
    """The joints of a URDF, in document order."""

    joints: tuple[UrdfJoint, ...]

    @classmethod
    def from_urdf(cls, text: str) -> Chain:
        try:
            robot = ET.fromstring(text)
        except ET.ParseError as e:
            raise BagError(f"robot description: not XML ({e})") from None
        joints = []
        for j in robot.iter("joint"):
            origin = j.find("origin")
            parent, child, axis = j.find("parent"), j.find("child"), j.find("axis")
            if parent is None or child is None:
                raise BagError(f"robot description: joint {j.get('name')!r} without parent/child")
            kind = j.get("type", "")
            xyz = _floats(origin.get("xyz") if origin is not None else None, "origin xyz")
            rpy = _floats(origin.get("rpy") if origin is not None else None, "origin rpy")
            a = _floats(axis.get("xyz") if axis is not None else "1 0 0", "axis")
            norm = math.sqrt(a[0] ** 2 + a[1] ** 2 + a[2] ** 2)
            if kind not in ("fixed", "revolute", "continuous") or norm == 0.0:
                raise BagError(f"robot description: joint {j.get('name')!r} of type {kind!r} "
                               f"(TF supports fixed, revolute and continuous joints)")
            joints.append(UrdfJoint(str(j.get("name")), kind, str(parent.get("link")),
                                    str(child.get("link")), xyz, rpy_quaternion(*rpy),
                                    (a[0] / norm, a[1] / norm, a[2] / norm)))
        return cls(tuple(joints))

    @property
    def moving(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints if j.kind != "fixed")

    def static(self) -> list[Transform]:
        """The fixed joints' transforms (``/tf_static``)."""
        return [Transform(j.parent, j.child, j.xyz, j.rotation)
                for j in self.joints if j.kind == "fixed"]

    def transforms(self, positions: Mapping[str, float]) -> list[Transform]:
        """The moving joints' transforms at ``positions`` (joint name -> rad): ``/tf``."""
        out = []
        for j in self.joints:
            if j.kind == "fixed":
                continue
            if j.name not in positions:
                raise BagError(f"robot description: no position for joint {j.name!r}")
            out.append(Transform(j.parent, j.child, j.xyz, quaternion_multiply(
                j.rotation, axis_angle(j.axis, float(positions[j.name])))))
        return out


def payload_mass(text: str, link: str) -> float | None:
    """The mass of ``link`` in a URDF (the payload the description was made for), or None."""
    try:
        robot = ET.fromstring(text)
    except ET.ParseError:
        return None
    for e in robot.iter("link"):
        if e.get("name") == link:
            mass = e.find("inertial/mass")
            try:
                return float(mass.get("value", "")) if mass is not None else None
            except ValueError:
                return None
    return None


_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
_VALUES = struct.Struct("<7d")


def tf_cdr(transforms: Sequence[Transform], stamp_ns: int) -> bytes:
    """:func:`tf_message`'s bytes written directly (little-endian CDR, as rosbag2 and
    rmw_fastrtps write it): a trial bag has ~150 of them, and building rosbags' message objects
    costs 20 times more. rosbags' serialisation is its oracle (test/test_bag_scene.py)."""
    buf = bytearray(b"\x00\x01\x00\x00")
    buf += _U32.pack(len(transforms))
    sec, nsec = stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000

    def align(n: int) -> None:
        buf.extend(bytes(-(len(buf) - 4) % n))      # CDR aligns after the encapsulation

    for t in transforms:
        align(4)
        buf += _STAMP.pack(sec, nsec)
        for name in (t.parent, t.child):
            align(4)
            text = name.encode() + b"\x00"
            buf += _U32.pack(len(text))
            buf += text
        align(8)
        buf += _VALUES.pack(*t.translation, *t.rotation)
    return bytes(buf)


def tf_message(transforms: Sequence[Transform], stamp_ns: int) -> bytes:
    """A TFMessage's CDR with every transform stamped ``stamp_ns``, through rosbags' typestore."""
    T = typestore().types
    stamp = T["builtin_interfaces/msg/Time"](sec=stamp_ns // 1_000_000_000,
                                             nanosec=stamp_ns % 1_000_000_000)
    msg = T[TF_TYPE](transforms=[T["geometry_msgs/msg/TransformStamped"](
        header=T["std_msgs/msg/Header"](stamp=stamp, frame_id=t.parent), child_frame_id=t.child,
        transform=T["geometry_msgs/msg/Transform"](
            translation=T["geometry_msgs/msg/Vector3"](x=t.translation[0], y=t.translation[1],
                                                       z=t.translation[2]),
            rotation=T["geometry_msgs/msg/Quaternion"](x=t.rotation[0], y=t.rotation[1],
                                                       z=t.rotation[2], w=t.rotation[3])))
        for t in transforms])
    return encode(TF_TYPE, msg)


def read_tf(data: bytes) -> list[tuple[int, Transform]]:
    """(stamp_ns, transform) of each transform of a TFMessage's CDR."""
    from weightlift_ros.rosio.typestore import decode, stamp_ns

    out = []
    for t in decode(TF_TYPE, data).transforms:
        tr, r = t.transform.translation, t.transform.rotation
        out.append((stamp_ns(t.header.stamp), Transform(
            t.header.frame_id, t.child_frame_id, (tr.x, tr.y, tr.z), (r.x, r.y, r.z, r.w))))
    return out


def compose_to(root: str, edges: Mapping[str, Transform]) -> dict[str, Transform]:
    """Every frame reachable from ``root`` through ``edges`` (child -> its parent's transform),
    as a transform from ``root``: the TF tree a listener would resolve."""
    out: dict[str, Transform] = {}

    def resolve(frame: str, depth: int = 0) -> Transform | None:
        if frame in out:
            return out[frame]
        e = edges.get(frame)
        if e is None or depth > len(edges):
            return None
        if e.parent == root:
            out[frame] = e
            return e
        up = resolve(e.parent, depth + 1)
        if up is None:
            return None
        out[frame] = up.then(e)
        return out[frame]

    for child in edges:
        resolve(child)
    return out
