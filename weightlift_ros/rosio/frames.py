"""The one mapping from the core's plane to the ROS-facing ``world`` frame (REP-103: z up).

The core (SPEC §1) works in a vertical plane with x to the right and y up, angles positive
counterclockwise. Everything ROS-facing that has a geometry (the URDF, the markers, TF) is in the
frame ``world``: z up, the arm in its x–z plane, the shoulder at the origin. The core's point
(x, y) is the world point (x, 0, y). The core's positive rotation sense, the out-of-plane axis
x_core × y_core, maps to to_world(1, 0) × to_world(0, 1) = (1, 0, 0) × (0, 0, 1) = (0, −1, 0):
every joint turns about world −y, so a positive angle still carries +x toward +z (counterclockwise
as seen from −y, the view in which the world picture is the core's picture: x right, z up).
"""

from __future__ import annotations

import math

import numpy as np

from weightlift_ros.model.units import FloatArray


def to_world(x: float, y: float) -> tuple[float, float, float]:
    """The core's plane point (x, y) in ``world``."""
    return (x, 0.0, y)


def _cross(a: tuple[float, float, float], b: tuple[float, float, float]) -> tuple[float, float, float]:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


# The world axis of every joint: the image of the core's positive rotation axis (module docstring).
JOINT_AXIS: tuple[float, float, float] = _cross(to_world(1.0, 0.0), to_world(0.0, 1.0))


def rotation_quaternion(phi: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of the rotation by the core angle ``phi`` about :data:`JOINT_AXIS`: the
    orientation in ``world`` of a link at absolute angle ``phi`` (its frame is the URDF's)."""
    s = math.sin(0.5 * phi)
    return (JOINT_AXIS[0] * s, JOINT_AXIS[1] * s, JOINT_AXIS[2] * s, math.cos(0.5 * phi))


def rotation_matrix(phi: float) -> FloatArray:
    """The 3×3 matrix of :func:`rotation_quaternion` (Rodrigues' formula about the joint axis)."""
    k = np.array(JOINT_AXIS)
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(phi) * kx + (1.0 - math.cos(phi)) * (kx @ kx)
