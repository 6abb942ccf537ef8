"""The robot description: a URDF of the arm generated from the core's :class:`World` (one source:
``config/arm.yaml``, and ``config/arena.yaml`` for the links' radius), in the REP-103 ``world``
frame of :mod:`weightlift_ros.rosio.frames`.

Tree: ``world`` → ``shoulder`` (continuous) → ``link1`` → ``elbow`` → ``link2`` → ``wrist`` →
``link3`` → ``payload_joint`` (fixed, at the tip) → ``payload``. A joint without a limit in the
model (``arm.limited_joints`` false) is continuous; a limited one is revolute with
±``arm.joint_limit_deg``. Every joint's effort limit is ``arm.torque_limit``. Each link's frame is
at its proximal joint with the arm's rest posture (q = 0, hanging straight down) as its zero, so
the URDF's joint positions are the core's q1 (absolute from straight down), q2, q3 (relative) as
they are. The links are uniform rods (SPEC §1); the payload is a point mass whose mass is a
parameter of the description.

What the model leaves open and the format requires (docs/interfaces.md, "Robot description"):
- a rod's inertia about its own axis: a slender rod has none, but consumers such as MuJoCo need a
  positive definite tensor. No joint of this arm can turn a link about its own axis, so the value
  cannot change the dynamics; it is a solid cylinder's m·r²/2 with r = ``arena.link_radius``.
- a velocity limit (required on every non-fixed joint's ``<limit>``): the model has none, so it is
  :data:`VELOCITY_LIMIT`, far above any speed the arm reaches.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np

from weightlift_ros.model.errors import ConfigError
from weightlift_ros.model.units import PAYLOAD_RANGE, outside
from weightlift_ros.model.world import World
from weightlift_ros.rosio import contract
from weightlift_ros.rosio.frames import JOINT_AXIS, to_world
from weightlift_ros.sim.geometry import joint_points

VELOCITY_LIMIT = 1000.0           # rad/s: "none" (module docstring)
LINK_RGBA = (0.2, 0.4, 0.9, 1.0)  # the markers' colours (nodes/markers.py)
PAYLOAD_RGBA = (0.9, 0.5, 0.1, 1.0)
ARENA_DEPTH = 0.05                # m: the obstacles' drawn thickness across the arm's plane
ARENA_RGBA = (0.5, 0.5, 0.5, 0.8)
GOAL_RGBA = (0.0, 0.8, 0.0, 0.5)  # the goal posture's line, GOAL_WIDTH m wide
GOAL_WIDTH = 0.02


def payload_diameter(payload: float) -> float:
    """The drawn sphere of the payload (m): grows with the mass, so a heavier lift looks heavier;
    the markers draw the same."""
    return 0.06 + 0.04 * math.sqrt(payload)


def _num(x: float) -> str:
    # repr: the shortest text that reads back as the very float, so a parser gets the model's value
    return repr(float(x))


def _vec(v: tuple[float, ...] | np.ndarray) -> str:
    return " ".join(_num(0.0 if x == 0 else x) for x in v)   # no "-0.0" in the text


def _inertial(parent: ET.Element, mass: float, com: np.ndarray,
              tensor: np.ndarray) -> None:
    inertial = ET.SubElement(parent, "inertial")
    ET.SubElement(inertial, "origin", xyz=_vec(com), rpy="0 0 0")
    ET.SubElement(inertial, "mass", value=_num(mass))
    ET.SubElement(inertial, "inertia", ixx=_num(tensor[0, 0]), ixy=_num(tensor[0, 1]),
                  ixz=_num(tensor[0, 2]), iyy=_num(tensor[1, 1]), iyz=_num(tensor[1, 2]),
                  izz=_num(tensor[2, 2]))


def _visual(parent: ET.Element, origin: np.ndarray, shape: str, material: str,
            size: dict[str, str]) -> None:
    visual = ET.SubElement(parent, "visual")
    ET.SubElement(visual, "origin", xyz=_vec(origin), rpy="0 0 0")
    geometry = ET.SubElement(visual, "geometry")
    ET.SubElement(geometry, shape, size)
    ET.SubElement(visual, "material", name=material)


def rod_inertia(mass: float, length: float, radius: float, direction: np.ndarray) -> np.ndarray:
    """Inertia tensor about the centre of mass of a uniform rod along the unit ``direction``:
    m·l²/12 about every axis across it (SPEC §1), m·r²/2 about its own (module docstring)."""
    u = np.outer(direction, direction)
    return mass * length * length / 12.0 * (np.eye(3) - u) + 0.5 * mass * radius * radius * u


def robot_description(world: World, payload: float = 0.0) -> str:
    """The URDF text of the arm of ``world`` holding ``payload`` kg at the tip."""
    lo, hi = PAYLOAD_RANGE
    if not (math.isfinite(payload) and lo <= payload <= hi):
        raise ValueError(outside("payload", payload, lo, hi, "kg"))
    arm = world.arm
    radius = world.arena.link_radius
    if radius <= 0.0:
        raise ConfigError("arena.link_radius: the robot description needs > 0 (the links' "
                          "drawn radius and spin inertia)")
    # The joints at the rest posture (q = 0): the core's own geometry, mapped into world.
    x1, y1, x2, y2, x3, y3 = joint_points(arm.packed(), np.zeros(3))
    joints = np.array([to_world(0.0, 0.0), to_world(x1, y1), to_world(x2, y2), to_world(x3, y3)])
    limits = [f"+-{math.degrees(arm.joint_limit):g} deg" if lim else "none"
              for lim in arm.limited_joints]

    robot = ET.Element("robot", name=contract.ROBOT_NAME)
    robot.append(ET.Comment(
        f" Generated by `weightlift urdf` (weightlift_ros.rosio.urdf) from the arm and arena "
        f"parameter files: do not edit. Payload {_num(payload)} kg. Joint limits "
        f"{', '.join(f'{n} {lim}' for n, lim in zip(arm.joint_names, limits, strict=True))}. "))
    for name, rgba in (("link", LINK_RGBA), ("payload", PAYLOAD_RGBA)):
        material = ET.SubElement(robot, "material", name=name)
        ET.SubElement(material, "color", rgba=_vec(rgba))
    ET.SubElement(robot, "link", name=contract.WORLD_FRAME)
    parent = contract.WORLD_FRAME
    for i, (joint, link) in enumerate(zip(arm.joint_names, contract.LINK_FRAMES, strict=True)):
        j = ET.SubElement(robot, "joint", name=joint,
                          type="revolute" if arm.limited_joints[i] else "continuous")
        ET.SubElement(j, "parent", link=parent)
        ET.SubElement(j, "child", link=link)
        # offset from the parent's frame (the previous joint; world for the shoulder)
        ET.SubElement(j, "origin", xyz=_vec(joints[i] - joints[max(i - 1, 0)]), rpy="0 0 0")
        ET.SubElement(j, "axis", xyz=_vec(JOINT_AXIS))
        if arm.limited_joints[i]:
            ET.SubElement(j, "limit", lower=_num(-arm.joint_limit), upper=_num(arm.joint_limit),
                          effort=_num(arm.torque_limit), velocity=_num(VELOCITY_LIMIT))
        else:
            ET.SubElement(j, "limit", effort=_num(arm.torque_limit),
                          velocity=_num(VELOCITY_LIMIT))
        rod = joints[i + 1] - joints[i]
        length = float(np.linalg.norm(rod))
        mass = arm.link_masses[i]
        elem = ET.SubElement(robot, "link", name=link)
        _inertial(elem, mass, 0.5 * rod, rod_inertia(mass, length, radius, rod / length))
        # the rod hangs along world -z at q = 0: a URDF cylinder's own axis
        _visual(elem, 0.5 * rod, "cylinder", "link", {"radius": _num(radius), "length": _num(length)})
        parent = link
    j = ET.SubElement(robot, "joint", name=contract.PAYLOAD_JOINT, type="fixed")
    ET.SubElement(j, "parent", link=parent)
    ET.SubElement(j, "child", link=contract.PAYLOAD_FRAME)
    ET.SubElement(j, "origin", xyz=_vec(joints[3] - joints[2]), rpy="0 0 0")
    elem = ET.SubElement(robot, "link", name=contract.PAYLOAD_FRAME)
    _inertial(elem, payload, np.zeros(3), np.zeros((3, 3)))      # a point mass
    _visual(elem, np.zeros(3), "sphere", "payload",
            {"radius": _num(0.5 * payload_diameter(payload))})
    ET.indent(robot)
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"
