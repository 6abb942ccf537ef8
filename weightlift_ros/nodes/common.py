"""What every node of the graph shares: the QoS of each topic of docs/interfaces.md, parameter
descriptor helpers and a main helper that shuts a node down cleanly on SIGINT/SIGTERM."""

from __future__ import annotations

import signal
import sys
import threading
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)

# --- topic names (docs/interfaces.md) -------------------------------------------------------
JOINT_STATES = "/joint_states"
COMMANDS = "/effort_controller/commands"
CLOCK = "/clock"
DIAGNOSTICS = "/diagnostics"
MARKERS = "/arm/markers"
TRIAL_START = "/motor_program/trial_start"
TRIALS = "/learner/trials"
JOINT_NAMES = ("shoulder", "elbow", "wrist")


def _qos(depth: int, reliable: bool = True, transient_local: bool = False) -> QoSProfile:
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if transient_local else DurabilityPolicy.VOLATILE,
    )


# Every sample is judged and recorded, and lockstep needs each one delivered.
JOINT_STATES_QOS = _qos(100)
# ros2_control's forward command controller convention; lockstep counts commands.
COMMANDS_QOS = _qos(10)
# Like ros2 bag play / Gazebo: only the newest time matters.
CLOCK_QOS = _qos(1, reliable=False)
# An event (contact, joint limit) must not be dropped.
DIAGNOSTICS_QOS = _qos(100)
# A late viewer still gets the arena.
MARKERS_QOS = _qos(1, transient_local=True)
# Tells the judge which sample is t = 0, also to a subscriber that joins late.
TRIAL_START_QOS = _qos(1, transient_local=True)
# One record per finished trial.
TRIALS_QOS = _qos(10, transient_local=True)


# --- parameter descriptors ------------------------------------------------------------------
def float_descriptor(description: str, lo: float | None = None, hi: float | None = None,
                     read_only: bool = False) -> ParameterDescriptor:
    d = ParameterDescriptor(type=ParameterType.PARAMETER_DOUBLE, description=description,
                            read_only=read_only)
    if lo is not None and hi is not None:
        d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi),
                                                     step=0.0)]
    return d


def int_descriptor(description: str, lo: int | None = None, hi: int | None = None,
                   read_only: bool = False) -> ParameterDescriptor:
    d = ParameterDescriptor(type=ParameterType.PARAMETER_INTEGER, description=description,
                            read_only=read_only)
    if lo is not None and hi is not None:
        d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
    return d


def string_descriptor(description: str, read_only: bool = False,
                      choices: Sequence[str] | None = None) -> ParameterDescriptor:
    text = description if not choices else f"{description} (one of {', '.join(choices)})"
    return ParameterDescriptor(type=ParameterType.PARAMETER_STRING, description=text,
                               read_only=read_only)


def float_array_descriptor(description: str, read_only: bool = False) -> ParameterDescriptor:
    return ParameterDescriptor(type=ParameterType.PARAMETER_DOUBLE_ARRAY,
                               description=description, read_only=read_only)


def rejected(reason: str) -> SetParametersResult:
    return SetParametersResult(successful=False, reason=reason)


def accepted() -> SetParametersResult:
    return SetParametersResult(successful=True, reason="")


def check_range(name: str, value: float, lo: float, hi: float, unit: str = "") -> str | None:
    """None if lo <= value <= hi (and finite), else a reason naming the field and range."""
    import math

    if not math.isfinite(value) or not lo <= value <= hi:
        u = f" {unit}" if unit else ""
        return f"{name} must be in [{lo:g}, {hi:g}]{u}, got {value!r}"
    return None


# --- main helper ----------------------------------------------------------------------------
N = TypeVar("N", bound=Node)


def run_node(node_cls: Callable[..., N], args: list[str] | None = None,
             executor_factory: Callable[[], Any] | None = None,
             **kwargs: Any) -> int:
    """Init rclpy, build the node, spin it until SIGINT/SIGTERM, then destroy it and shut down
    cleanly (exit code 0 on a signal). ``executor_factory`` picks the executor (default
    SingleThreadedExecutor); the node may define ``close()`` to stop its own threads first."""
    argv = sys.argv if args is None else args
    rclpy.init(args=argv, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    stop = threading.Event()
    executor = (executor_factory or SingleThreadedExecutor)()

    def _on_signal(signum: int, _frame: object) -> None:
        stop.set()
        # Wakes the executor's wait so spin returns promptly.
        rclpy.try_shutdown()

    signal.signal(signal.SIGINT, _on_signal)
    signal.signal(signal.SIGTERM, _on_signal)
    node: N | None = None
    code = 0
    try:
        node = node_cls(**kwargs)
        executor.add_node(node)
        while not stop.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        code = 1
        raise
    finally:
        if node is not None:
            close = getattr(node, "close", None)
            if callable(close):
                close()
            try:
                executor.remove_node(node)
            except Exception:  # noqa: BLE001 - the context may already be gone
                pass
            node.destroy_node()
        try:
            executor.shutdown(timeout_sec=1.0)
        except Exception:  # noqa: BLE001
            pass
        rclpy.try_shutdown()
    return code
