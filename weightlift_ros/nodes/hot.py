"""The hot path. A sample and its command cross two processes per 1 ms step; through rclpy's
executors that costs 250-600 us per round trip on this machine (docs/ros_performance.md). So each
node serves its one hot subscription from a dedicated thread that waits on its own rcl wait set
(:class:`HotSubscriptions`, outside every executor), takes the serialized bytes and reads only the
fields it needs (:func:`read_joint_state`, :func:`read_command`); hot messages are published as
preallocated CDR buffers patched in place (:class:`JointStateWriter`, :class:`CommandWriter`,
:class:`ClockWriter`). Services, parameters and slow timers stay on an ordinary executor.
"""

from __future__ import annotations

import ctypes
import os
import threading
from collections.abc import Callable, Sequence
from typing import Any

from rclpy.callback_groups import CallbackGroup
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.subscription import Subscription


# --- the hot path ---------------------------------------------------------------------------
class HotCallbackGroup(CallbackGroup):
    """For entities that a node's own thread serves: no executor ever waits on or runs them."""

    def can_execute(self, entity: object) -> bool:
        return False

    def beginning_execution(self, entity: object) -> bool:
        return False

    def ending_execution(self, entity: object) -> None:
        pass


class HotSubscriptions:
    """An rcl wait set over raw subscriptions (created with ``callback_group=node.hot_group``,
    ``raw=True``) plus a guard condition, for one dedicated thread. ``wait`` releases the GIL."""

    def __init__(self, node: Node, subscriptions: Sequence[Subscription],
                 group: HotCallbackGroup) -> None:
        self._subs = list(subscriptions)
        self._handles = [s.handle for s in self._subs]
        self._types = [s.msg_type for s in self._subs]
        self._guard = node.create_guard_condition(lambda: None, callback_group=group)
        self._ws = _rclpy.WaitSet(len(self._subs), 1, 0, 0, 0, 0, node.context.handle)

    def wait(self, timeout_ns: int) -> None:
        """Until a message or :meth:`wake`, at most ``timeout_ns`` (-1: forever)."""
        ws = self._ws
        ws.clear_entities()
        for h in self._handles:
            ws.add_subscription(h)
        ws.add_guard_condition(self._guard.handle)
        ws.wait(timeout_ns)

    def take(self, i: int) -> bytes | None:
        """The next serialized message of subscription ``i``, or None (never blocks)."""
        got = self._handles[i].take_message(self._types[i], True)
        return None if got is None else got[0]

    def wake(self) -> None:
        self._guard.trigger()


class HotRequests:
    """Work that the executor thread hands to a node's hot thread, to run between two steps: the
    hot thread alone then touches its state (the plant, the armed trial), with no lock in the
    step itself."""

    def __init__(self, hot: HotSubscriptions) -> None:
        self._hot = hot
        self._todo: list[Callable[[], None]] = []
        self._lock = threading.Lock()

    def call(self, fn: Callable[[], Any], timeout: float = 5.0) -> Any:
        """Run ``fn`` in the hot thread and return its result; TimeoutError if that thread does
        not get to it within ``timeout`` s. Re-raises what ``fn`` raised."""
        done = threading.Event()
        box: list[Any] = []
        err: list[BaseException] = []

        def run() -> None:
            try:
                box.append(fn())
            except Exception as e:  # noqa: BLE001 - handed back to the caller
                err.append(e)
            finally:
                done.set()

        with self._lock:
            self._todo.append(run)
        self._hot.wake()
        if not done.wait(timeout):
            raise TimeoutError("the node's step loop did not answer")
        if err:
            raise err[0]
        return box[0] if box else None

    def run_pending(self) -> None:
        """In the hot thread: run what was handed over (cheap when nothing was)."""
        if self._todo:
            with self._lock:
                todo, self._todo = self._todo, []
            for fn in todo:
                fn()


def lower_timer_slack() -> None:
    """1 us timer slack for the calling thread (Linux default 50 us): sleeps and timed waits then
    end closer to their deadline."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(29, 1, 0, 0, 0)    # PR_SET_TIMERSLACK
    except (OSError, AttributeError):
        pass


def raise_priority(priority: int, logger: Any) -> int:
    """SCHED_FIFO at ``priority`` for the calling thread (Linux); returns the priority in effect
    (0 if not permitted or ``priority`` is 0, with a warning in the first case)."""
    if priority <= 0:
        return 0
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as e:
        logger.warn(f"rt_priority {priority}: SCHED_FIFO not permitted ({e}); normal scheduling")
        return 0
    return priority


def fifo_other_threads(priority: int, logger: Any, keep: Sequence[int] = ()) -> None:
    """SCHED_FIFO at ``priority`` for every thread of this process but those in ``keep`` (native
    thread ids): the executor thread and DDS's receive threads. The step thread needs the GIL
    after each wait; if a normal-priority thread holding it is preempted by other programs, the
    step thread waits for it (priority inversion through the GIL, measured: 100 ms stalls on
    the loaded 2-core machine). At FIFO the holder runs until it drops the GIL."""
    if priority <= 0:
        return
    for tid in os.listdir("/proc/self/task"):
        if int(tid) in keep:
            continue
        try:
            os.sched_setscheduler(int(tid), os.SCHED_FIFO, os.sched_param(priority))
        except OSError as e:
            logger.warn(f"SCHED_FIFO {priority} for thread {tid} not permitted ({e})")
            return
