"""The ROS contract (docs/interfaces.md) as plain data: topic names and types, and the QoS each
publisher offers with the reason for it."""

from __future__ import annotations

from dataclasses import dataclass

# --- topics (docs/interfaces.md) ------------------------------------------------------------
JOINT_STATES = "/joint_states"
COMMANDS = "/effort_controller/commands"
DIAGNOSTICS = "/diagnostics"
TRIAL_START = "/motor_program/trial_start"
TRIALS = "/learner/trials"
CLOCK = "/clock"


@dataclass(frozen=True)
class TopicSpec:
    """A topic's type and the QoS its publisher offers (docs/interfaces.md)."""

    name: str
    msgtype: str
    depth: int
    reliable: bool = True
    transient_local: bool = False


TOPICS: dict[str, TopicSpec] = {t.name: t for t in (
    TopicSpec(JOINT_STATES, "sensor_msgs/msg/JointState", 1000),
    TopicSpec(COMMANDS, "std_msgs/msg/Float64MultiArray", 1000),
    TopicSpec(DIAGNOSTICS, "diagnostic_msgs/msg/DiagnosticArray", 100),
    TopicSpec(TRIAL_START, "std_msgs/msg/Header", 1, transient_local=True),
    TopicSpec(TRIALS, "diagnostic_msgs/msg/DiagnosticStatus", 10, transient_local=True),
    TopicSpec(CLOCK, "rosgraph_msgs/msg/Clock", 1, reliable=False),
)}
# What a trial bag holds by default, and what judging a trial needs of it.
RECORDED = (JOINT_STATES, COMMANDS, DIAGNOSTICS, TRIAL_START, TRIALS)
JUDGED = (JOINT_STATES, DIAGNOSTICS, TRIAL_START)


MARKERS = "/arm/markers"
JOINT_NAMES = ("shoulder", "elbow", "wrist")
DRIVER_NODE = "arm_simulator"
CONTROLLER_NODE = "motor_program"
# The /diagnostics status names of the driver (docs/interfaces.md, "/diagnostics").
DRIVER_STATUS = "arm_simulator: driver"
DRIVER_EVENT = "arm_simulator: event"
