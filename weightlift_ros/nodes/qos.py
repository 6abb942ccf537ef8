"""The contract's QoS (:data:`weightlift_ros.rosio.contract.TOPICS`, where each profile's reason
is written) as rclpy profiles."""

from __future__ import annotations

from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy

from weightlift_ros.rosio import contract


def profile(topic: str, depth: int | None = None, lease: bool = False) -> QoSProfile:
    """The QoS ``topic``'s publisher offers; ``depth`` overrides the history depth (a reader's
    depth does not affect matching). With ``lease`` the contract's liveliness lease too: what its
    publisher offers and what a reader that watches the writer's liveliness requests; a reader
    without it accepts every writer (a replayed bag's has no lease)."""
    spec = contract.TOPICS[topic]
    with_lease: dict[str, object] = {} if spec.lease is None or not lease else {
        "liveliness": LivelinessPolicy.AUTOMATIC,
        "liveliness_lease_duration": Duration(nanoseconds=round(spec.lease * 1e9))}
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=spec.depth if depth is None else depth,
        reliability=ReliabilityPolicy.RELIABLE if spec.reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if spec.transient_local
                    else DurabilityPolicy.VOLATILE),
        **with_lease,
    )


JOINT_STATES_QOS = profile(contract.JOINT_STATES)
COMMANDS_QOS = profile(contract.COMMANDS)
CLOCK_QOS = profile(contract.CLOCK)
DIAGNOSTICS_QOS = profile(contract.DIAGNOSTICS)
MARKERS_QOS = profile(contract.MARKERS)
ROBOT_DESCRIPTION_QOS = profile(contract.ROBOT_DESCRIPTION, lease=True)
TRIAL_START_QOS = profile(contract.TRIAL_START, lease=True)
TRIALS_QOS = profile(contract.TRIALS)
