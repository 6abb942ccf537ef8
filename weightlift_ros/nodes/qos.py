"""The contract's QoS (:mod:`weightlift_ros.rosio.contract`) as rclpy profiles."""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy


def _qos(depth: int, reliable: bool = True, transient_local: bool = False) -> QoSProfile:
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if transient_local else DurabilityPolicy.VOLATILE,
    )


# Every sample is judged and recorded, and lockstep needs each one delivered. Keep-last (not
# keep-all) so that a stalled recorder can never block the driver; the depth of 1000 (1 s of
# samples) lets a recorder that falls behind for a moment - lockstep runs several times faster
# than real time - catch up without losing a sample.
JOINT_STATES_QOS = _qos(1000)
# ros2_control's forward command controller convention; lockstep counts commands. The writer
# keeps the last 1000 (like /joint_states) so that a second reader - the learner's recorder - that
# stalls for a moment is repaired from the history instead of losing commands (a reliable writer
# repairs only from what it still holds). Depth does not affect QoS compatibility.
COMMANDS_QOS = _qos(1000)
# Like ros2 bag play / Gazebo: only the newest time matters.
CLOCK_QOS = _qos(1, reliable=False)
# An event (contact, joint limit) must not be dropped.
DIAGNOSTICS_QOS = _qos(100)
# A late viewer still gets the arena.
MARKERS_QOS = _qos(1, transient_local=True)
# Tells the judge which sample is t = 0, also to a subscriber that joins late.
TRIAL_START_QOS = _qos(1, transient_local=True)
# One record per finished trial; a late subscriber gets the last ten.
TRIALS_QOS = _qos(10, transient_local=True)
