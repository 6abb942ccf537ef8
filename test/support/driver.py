"""Driving a lockstep or realtime driver process from a test's rclpy node playing the
controller: the newest sample, one lockstep step, a matching driver status."""

from __future__ import annotations

import numpy as np

from test.ros_graph_client import GraphClient
from weightlift_ros.model.world import World
from weightlift_ros.rosio import cdr, contract

WORLD = World.load()
JOINT_NAMES = WORLD.arm.joint_names
DT = WORLD.arm.dt_ns


def newest(client: GraphClient) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    msgs = client.wait_for(lambda: client.raw(contract.JOINT_STATES), 10, "a sample", 0.0002)
    reader = cdr.JointStateReader(JOINT_NAMES)
    stamp = reader.read(msgs[-1][1])
    return stamp, reader.q.copy(), reader.qd.copy(), reader.effort.copy()


def step(client: GraphClient, command: list[float] | bytes, after_ns: int) -> tuple[int, np.ndarray,
                                                                                    np.ndarray, np.ndarray]:
    """Lockstep: answer the newest sample with ``command``, return the sample it produced."""
    if isinstance(command, bytes):
        client.cmd_pub.publish(command)
    else:
        client.send_command(command)
    return client.wait_for(lambda: (s := newest(client))[0] > after_ns and s, 10,
                           "the next sample", interval=0.0002)


def status_with(client: GraphClient, cond: object, timeout: float = 5.0) -> dict[str, str]:
    """The first 1 Hz driver status (recorded from now on) for which ``cond(status)`` holds."""
    n0 = len(client.statuses())
    return client.wait_for(lambda: next((s for s in client.statuses()[n0:] if cond(s)),  # type: ignore[operator]
                                        None), timeout, "a matching driver status", 0.05)
