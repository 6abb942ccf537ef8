"""A node's ``main``: init rclpy, spin the node until SIGINT/SIGTERM, stop its own threads,
destroy it and shut down, with exit codes that mean one thing each."""

from __future__ import annotations

import signal
import sys
import threading
from collections.abc import Callable
from typing import Any, TypeVar

import rclpy
from rclpy.exceptions import InvalidHandle, ParameterException
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.lifecycle import LifecycleNode
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from weightlift_ros.nodes import dds_profile
from weightlift_ros.nodes.errors import StartupError
from weightlift_ros.nodes.hot import EXECUTOR, HotThread
from weightlift_ros.run.exit_codes import ExitCode

# --- main helper ----------------------------------------------------------------------------
N = TypeVar("N", bound=Node)
# A node's exit codes (run/exit_codes.py): DONE after SIGINT/SIGTERM, FAILED its hot loop
# failed, BAD_INPUT a bad parameter, NOT_ALONE another graph or driver holds this domain and
# namespace.


def run_node(node_cls: Callable[..., N], args: list[str] | None = None,
             executor_factory: Callable[[N], Any] | None = None, **kwargs: Any) -> int:
    """Init rclpy, build the node, spin it until SIGINT/SIGTERM, then stop the node's own threads
    (its ``close()``, if it has one), destroy it and shut down. Returns the exit code: 0 after a
    signal, 2 (``BAD_INPUT``) for a :class:`StartupError` (its message printed on one line)."""
    argv = sys.argv if args is None else args
    dds_profile.use_profile()
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()

    def _on_signal(signum: int, _frame: object) -> None:
        stop.set()

    signal.signal(signal.SIGINT, _on_signal)
    signal.signal(signal.SIGTERM, _on_signal)
    executor: Any = None
    node: N | None = None
    code: int = ExitCode.DONE
    try:
        node = node_cls(**kwargs)
        executor = executor_factory(node) if executor_factory else SingleThreadedExecutor()
        executor.add_node(node)
        while not stop.is_set() and rclpy.ok():
            try:
                executor.spin_once(timeout_sec=0.25)
            except InvalidHandle:
                # rclpy's multi-threaded executor: an entity destroyed in a callback on another
                # thread (a lifecycle cleanup) while this one built its wait set; the next spin
                # builds it from the node's entities as they are now
                continue
    except StartupError as e:
        print(f"error: {e}", file=sys.stderr, flush=True)
        code = ExitCode.BAD_INPUT
    except ParameterException as e:       # a value from a params file or -p out of its range
        print(f"error: {e}", file=sys.stderr, flush=True)
        code = ExitCode.BAD_INPUT
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            close = getattr(node, "close", None)
            if callable(close):
                close()
            try:
                if executor is not None:
                    executor.remove_node(node)
            except Exception:  # noqa: BLE001 - the context may already be gone
                pass
            node.destroy_node()
            # A node whose own thread failed sets exit_code (and signals the process).
            code = code or int(getattr(node, "exit_code", 0))
        try:
            if executor is not None:
                executor.shutdown(timeout_sec=1.0)
        except Exception:  # noqa: BLE001
            pass
        rclpy.try_shutdown()
    return code


class HotNode(Node):
    """A node whose hot loop runs in a thread of its own (``self.loop``, a
    :class:`~weightlift_ros.nodes.hot.HotThread`): the loop's exit code is the node's, and closing
    the node stops the loop."""

    loop: HotThread

    @property
    def exit_code(self) -> int:
        return self.loop.exit_code

    def close(self) -> None:
        self.loop.close()


class HotLifecycleNode(LifecycleNode):
    """A managed (lifecycle) node whose hot loop, ``self.loop``, is made by each activation (none
    before the first); its exit code is the loop's, and closing the node stops the loop."""

    loop: HotThread

    @property
    def exit_code(self) -> int:
        loop = getattr(self, "loop", None)
        return loop.exit_code if loop is not None else 0

    def close(self) -> None:
        loop = getattr(self, "loop", None)
        if loop is not None:
            loop.close()


def _hot_executor(node: Node) -> Any:
    """One executor thread on the rcl wait-set path; on the public-rclpy fallback a second one, so
    that the hot subscriptions' callbacks go on while a service waits for the hot thread (else a
    sample published before a stop could reach the hot thread only after the next start)."""
    hot = getattr(node, "hot", None)
    # A managed node not configured yet has no subscriptions: its path is not known yet.
    if (hot is None and isinstance(node, HotLifecycleNode)) or (
            hot is not None and hot.path == EXECUTOR):
        return MultiThreadedExecutor(num_threads=2)
    return SingleThreadedExecutor()


def run_hot_node(node_cls: Callable[..., N], args: list[str] | None = None) -> int:
    # The executor thread must hand the GIL to the hot loop within 0.2 ms, not CPython's 5 ms.
    sys.setswitchinterval(0.0002)
    return run_node(node_cls, args, _hot_executor)
