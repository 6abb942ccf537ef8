"""The contract's QoS (:data:`weightlift_ros.rosio.contract.TOPICS`, where each profile's reason
is written) as rclpy profiles."""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from weightlift_ros.rosio import contract


def profile(topic: str, depth: int | None = None) -> QoSProfile:
    """The QoS ``topic``'s publisher offers; ``depth`` overrides the history depth (a reader's
    depth does not affect matching)."""
    spec = contract.TOPICS[topic]
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=spec.depth if depth is None else depth,
        reliability=ReliabilityPolicy.RELIABLE if spec.reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if spec.transient_local
                    else DurabilityPolicy.VOLATILE),
    )


JOINT_STATES_QOS = profile(contract.JOINT_STATES)
COMMANDS_QOS = profile(contract.COMMANDS)
CLOCK_QOS = profile(contract.CLOCK)
DIAGNOSTICS_QOS = profile(contract.DIAGNOSTICS)
MARKERS_QOS = profile(contract.MARKERS)
ROBOT_DESCRIPTION_QOS = profile(contract.ROBOT_DESCRIPTION)
TRIAL_START_QOS = profile(contract.TRIAL_START)
TRIALS_QOS = profile(contract.TRIALS)
