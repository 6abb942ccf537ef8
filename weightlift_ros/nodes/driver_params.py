"""The driver's parameters (docs/interfaces.md, "Parameters"; values: config/nodes.yaml): their
declarations with ranges and descriptions, and the check that refuses a value out of range
(naming the parameter and the range) so that the node keeps its old one."""

from __future__ import annotations

from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter

from weightlift_ros.model.errors import ConfigError
from weightlift_ros.model.units import (
    DERIVED_SEED_RANGE,
    NOISE_STD_RANGE,
    PAYLOAD_RANGE,
    outside,
    range_error,
)
from weightlift_ros.nodes import descriptors
from weightlift_ros.nodes.defaults import Defaults
from weightlift_ros.nodes.errors import StartupError
from weightlift_ros.rosio import contract

PRIORITY_RANGE = (0, 98)          # the other threads of the process run one below

# name: (lo, hi, description); doubles get rclpy range descriptors. Values: config/nodes.yaml.
FLOAT_PARAMS: dict[str, tuple[float, float, str]] = {
    contract.PAYLOAD_MASS: (*PAYLOAD_RANGE,
                            "kg, point mass at the tip; takes effect at the next ~/reset"),
    contract.NOISE_Q_STD: (*NOISE_STD_RANGE,
                           "rad, sensor noise on the measured angles; takes effect at the next ~/reset"),
    contract.NOISE_QD_STD: (*NOISE_STD_RANGE,
                            "rad/s, sensor noise on the measured velocities; takes effect at the next "
                            "~/reset"),
    "watchdog_timeout": (0.001, 10.0,
                         "s, realtime: a command older than this is replaced by zero torque; takes "
                         "effect at once"),
    "marker_period": (0.01, 10.0, "s between /arm/markers messages (wall clock); takes effect at once"),
}


def declare(node: Node) -> None:
    """Every driver parameter on ``node``, at config/nodes.yaml's value (a value missing there
    stops the start, naming the file and the key)."""
    try:
        _declare(node, Defaults(contract.DRIVER_NODE))
    except ConfigError as e:
        raise StartupError(str(e)) from None


def _declare(node: Node, d: Defaults) -> None:
    for name, (lo, hi, text) in FLOAT_PARAMS.items():
        node.declare_parameter(name, float(d[name]), descriptors.float_descriptor(text, lo, hi))
    node.declare_parameter(contract.NOISE_SEED, int(d[contract.NOISE_SEED]),
                           descriptors.int_descriptor(
                               "seed of the sensor noise stream; takes effect at the next ~/reset",
                               *DERIVED_SEED_RANGE))
    node.declare_parameter("rt_priority", int(d["rt_priority"]), descriptors.int_descriptor(
        "realtime mode: SCHED_FIFO priority of the step thread, as ros2_control's controller "
        "manager uses (0: normal scheduling; lockstep never raises it)", *PRIORITY_RANGE,
        read_only=True))
    node.declare_parameter(contract.MODE, str(d[contract.MODE]), descriptors.string_descriptor(
        "realtime: wall-clock 1 kHz; lockstep: one step per command", True, contract.MODES))
    node.declare_parameter("arm_file", str(d["arm_file"]), descriptors.string_descriptor(
        "arm and task parameter file (path, or name in the package's config folder)", True))
    node.declare_parameter("arena_file", str(d["arena_file"]), descriptors.string_descriptor(
        "arena parameter file (path, or name in the package's config folder)", True))
    node.declare_parameter(contract.AUTOSTART, bool(d[contract.AUTOSTART]),
                           descriptors.bool_descriptor(
        "configure and activate at start-up (false: wait for the lifecycle services)", True))
    node.declare_parameter(contract.BARE, bool(d[contract.BARE]), descriptors.bool_descriptor(
        "offer only /joint_states and /effort_controller/commands, like a ros2_control arm: "
        "no ~/reset, /diagnostics, /clock, markers or description, no contact test; "
        "payload_mass takes effect at once, ~/place_at_start stands in for an operator", True))


def check(params: list[Parameter]) -> SetParametersResult:
    """Refuse a value out of its range, with the parameter's name and the range."""
    for p in params:
        if p.name in FLOAT_PARAMS:
            lo, hi, _ = FLOAT_PARAMS[p.name]
            err = range_error(p.name, p.value, lo, hi)
            if err:
                return descriptors.rejected(err)
        elif p.name == contract.NOISE_SEED:
            v = p.value
            lo_s, hi_s = DERIVED_SEED_RANGE
            if isinstance(v, bool) or not isinstance(v, int) or not lo_s <= v <= hi_s:
                return descriptors.rejected(outside(contract.NOISE_SEED, repr(v), lo_s, hi_s))
    return descriptors.accepted()
