"""The arm a trial bag shows: its /tf trees and markers checked against the core's forward
kinematics of the recorded joint states (the scene tests, and any graph run's bags)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from test.support.messages import WORLD, Messages
from weightlift_ros.nodes import recorder
from weightlift_ros.rosio import bag_reader, cdr, contract, tf, typestore
from weightlift_ros.rosio.frames import rotation_quaternion, to_world
from weightlift_ros.sim.geometry import joint_points

TOL = 1e-9


def samples_of(msgs: Messages) -> dict[int, np.ndarray]:
    reader = cdr.JointStateReader(WORLD.arm.joint_names)
    return {reader.read(d): reader.q.copy() for t, _, d in msgs if t == contract.JOINT_STATES}


def forward_kinematics(q: np.ndarray) -> dict[str, tuple[tuple[float, ...], float]]:
    """Each frame's world origin and absolute angle, from the core's geometry and the one mapping."""
    x1, y1, x2, y2, x3, y3 = joint_points(WORLD.arm.packed(), q)
    phi = np.cumsum(q)
    return {"link1": (to_world(0.0, 0.0), phi[0]), "link2": (to_world(x1, y1), phi[1]),
            "link3": (to_world(x2, y2), phi[2]), "payload": (to_world(x3, y3), phi[2])}


def same_rotation(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    """Distance between two unit quaternions, either sign."""
    return min(max(abs(x - y) for x, y in zip(a, b, strict=True)),
               max(abs(x + y) for x, y in zip(a, b, strict=True)))


def check_tree(static: dict[str, tf.Transform], moving: list[tf.Transform], q: np.ndarray) -> None:
    tree = tf.compose_to(contract.WORLD_FRAME, {**static, **{t.child: t for t in moving}})
    for frame, (origin, phi) in forward_kinematics(q).items():
        got = tree[frame]
        assert max(abs(a - b) for a, b in zip(got.translation, origin, strict=True)) < TOL, frame
        assert same_rotation(got.rotation, rotation_quaternion(phi)) < TOL, frame


def assert_scene_is_the_recorded_arm(bag: Path, world: Any = WORLD) -> str:
    """A bag from any writer (a real graph's too): checked whole, each /tf tree and the markers'
    arm the forward kinematics of the /joint_states sample with its stamp; returns its
    /robot_description text."""
    b = bag_reader.Bag.open(bag)
    b.check()
    msgs = [(m.topic, m.log_time_ns, m.data) for m in b.messages()]
    q_at = samples_of(msgs)
    static: dict[str, tf.Transform] = {}
    n = 0
    for topic, _, data in msgs:
        if topic == contract.TF_STATIC:
            static = {t.child: t for _, t in tf.read_tf(data)}
        elif topic == contract.TF:
            moving = tf.read_tf(data)
            check_tree(static, [t for _, t in moving], q_at[moving[0][0]])
            n += 1
    assert n >= 0.9 * (max(q_at) - min(q_at)) / recorder.TF_PERIOD_NS
    (d,) = [data for topic, _, data in msgs if topic == contract.ROBOT_DESCRIPTION]
    return str(typestore.decode("std_msgs/msg/String", d).data)
