"""The hot path. A sample and its command cross two processes per 1 ms step; through rclpy's
executors that costs 250-600 us per round trip on this machine (docs/ros_performance.md). So each
node serves its one hot subscription from a dedicated thread that waits on its own rcl wait set
(:class:`HotSubscriptions`, outside every executor), takes the serialized bytes and reads only the
fields it needs (:class:`~weightlift_ros.rosio.cdr.JointStateReader`,
:func:`~weightlift_ros.rosio.cdr.read_command`); hot messages are published as preallocated CDR
buffers patched in place (:mod:`weightlift_ros.rosio.cdr`'s writers). Services, parameters and
slow timers stay on an ordinary executor.

The wait set and the raw take are rclpy's private API (``rclpy.impl.implementation_singleton``,
``Subscription.handle.take_message``); this module is the only user of it. :class:`HotSubscriptions`
probes it when it is built and, if it is not usable (an rclpy upgrade), or if
``WEIGHTLIFT_RCLPY_PUBLIC=1``, serves the same interface from the public API instead: the node's
executor runs the subscriptions' callbacks, which queue the bytes for the dedicated thread. That
is slower (an executor callback per message), never different: the bytes and their order are
the same.
"""

from __future__ import annotations

import ctypes
import os
import signal
import threading
import traceback
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any

from rclpy.callback_groups import CallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.qos import HistoryPolicy
from rclpy.subscription import Subscription

from weightlift_ros.nodes.errors import StartupError
from weightlift_ros.nodes.receive import ReceivePath
from weightlift_ros.run.exit_codes import ExitCode

PUBLIC_ENV = "WEIGHTLIFT_RCLPY_PUBLIC"
DDS_THREAD_ENV = "WEIGHTLIFT_DDS_THREAD"
DDS_THREAD = "DDS receive thread (private rcl API)"
WAIT_SET = "rcl wait set (private rclpy API)"
EXECUTOR = "executor callbacks (public rclpy API)"
_announced = False          # which path is in use is logged once per process


# --- the hot path ---------------------------------------------------------------------------
class HotCallbackGroup(CallbackGroup):
    """For entities that a node's own thread serves: no executor ever waits on or runs them.
    (On the public path :class:`HotSubscriptions` moves its subscriptions to an ordinary group.)"""

    def can_execute(self, entity: object) -> bool:
        return False

    def beginning_execution(self, entity: object) -> bool:
        return False

    def ending_execution(self, entity: object) -> None:
        pass


class _WaitSetPath:
    """The fast path: an rcl wait set over the raw subscriptions plus a guard condition; ``wait``
    releases the GIL. Building it is the probe: every private attribute it uses is looked up,
    and one wait (on the triggered guard) and one take per subscription are done."""

    def __init__(self, node: Node, subs: Sequence[Subscription], group: HotCallbackGroup) -> None:
        from rclpy.impl.implementation_singleton import rclpy_implementation

        self._handles = [s.handle for s in subs]
        self._types = [s.msg_type for s in subs]
        for h in self._handles:
            if not callable(getattr(h, "take_message", None)):
                raise AttributeError(f"{type(h).__name__} has no take_message")
        self._ws = rclpy_implementation.WaitSet(len(subs), 1, 0, 0, 0, 0, node.context.handle)
        self._guard = node.create_guard_condition(lambda: None, callback_group=group)
        try:
            self._guard.trigger()
            self.wait(0)
            if not self._ws.is_ready("guard_condition", 0):
                raise RuntimeError("a triggered guard condition does not end the wait")
            # A take on a fresh subscription finds a message only from a transient-local
            # publisher; such a message is kept and handed out first (:attr:`early`).
            self.early: list[deque[bytes]] = [deque() for _ in subs]
            for i, q in enumerate(self.early):
                while (b := self.take(i)) is not None:
                    if not isinstance(b, bytes):
                        raise TypeError(f"take_message gave {type(b).__name__}, not bytes")
                    q.append(b)
        except BaseException:
            node.destroy_guard_condition(self._guard)
            raise

    def wait(self, timeout_ns: int) -> None:
        ws = self._ws
        ws.clear_entities()
        for h in self._handles:
            ws.add_subscription(h)
        ws.add_guard_condition(self._guard.handle)
        ws.wait(timeout_ns)

    def take(self, i: int) -> bytes | None:
        got = self._handles[i].take_message(self._types[i], True)
        return None if got is None else got[0]

    def wake(self) -> None:
        self._guard.trigger()


class _ExecutorPath:
    """The public path: the node's executor runs the subscriptions' callbacks (in its own
    thread), which append the bytes to one queue per subscription - as deep as the
    subscription's history, so a slow taker loses the oldest, as from the DDS reader - and
    notify the condition the dedicated thread waits on."""

    def __init__(self, node: Node, subs: Sequence[Subscription]) -> None:
        self._cond = threading.Condition()
        self._woken = False
        self._queues: list[deque[bytes]] = []
        group = ReentrantCallbackGroup()        # the callbacks only append: safe in parallel
        for s in subs:
            keep_last = s.qos_profile.history != HistoryPolicy.KEEP_ALL
            q: deque[bytes] = deque(maxlen=s.qos_profile.depth if keep_last else None)
            self._queues.append(q)
            s.callback = self._queue_into(q)
            s.callback_group = group
            group.add_entity(s)
        if node.executor is not None:
            node.executor.wake()                # a wait already under way did not see them

    def _queue_into(self, q: deque[bytes]) -> Callable[[bytes], None]:
        cond = self._cond

        def on_message(b: bytes) -> None:
            q.append(b)             # before the lock: a waiter that checks under it sees b
            with cond:
                cond.notify()

        return on_message

    def wait(self, timeout_ns: int) -> None:
        with self._cond:
            if not self._woken and not any(self._queues):
                self._cond.wait(None if timeout_ns < 0 else timeout_ns * 1e-9)
            self._woken = False

    def take(self, i: int) -> bytes | None:
        try:
            return self._queues[i].popleft()
        except IndexError:
            return None

    def wake(self) -> None:
        with self._cond:
            self._woken = True
            self._cond.notify()


def _flag(name: str, unset: bool) -> bool:
    v = os.environ.get(name, "")
    if v not in ("", "0", "1"):
        raise StartupError(f"{name}: {v!r} is not one of 0, 1")
    return unset if v == "" else v == "1"


def forced_public() -> bool:
    """Whether ``WEIGHTLIFT_RCLPY_PUBLIC`` asks for the public path (``1``; unset or ``0``: no)."""
    return _flag(PUBLIC_ENV, False)


def dds_thread_allowed() -> bool:
    """Whether the DDS-thread delivery may serve a node that offers it (``WEIGHTLIFT_DDS_THREAD``
    unset or ``1``; ``0``: the wait set). On by default: on a quiet machine a lockstep step took
    199 us on it against 237 on the wait set, faster in each of three interleaved rounds
    (docs/ros_performance.md, "The DDS thread by default")."""
    return _flag(DDS_THREAD_ENV, True)


class HotSubscriptions:
    """Raw subscriptions (created with ``callback_group=group``, a :class:`HotCallbackGroup`, and
    ``raw=True``) served to one dedicated thread:

    - ``wait(timeout_ns)``: until a message or :meth:`wake`, at most ``timeout_ns`` (-1: forever);
    - ``take(i) -> bytes | None``: the next serialized message of subscription ``i``, or None
      (never blocks);
    - ``wake()``: end a ``wait`` now (from any thread).

    ``path`` says which implementation serves them: with ``dds_thread`` and
    :data:`DDS_THREAD_ENV` unset or 1, the DDS receive thread (:data:`DDS_THREAD`, nodes/receive.py: a
    function given to :meth:`deliver` takes the messages there, and ``wait`` ends only on
    ``wake()`` or its timeout); else, or if that probe fails, the rcl wait set (:data:`WAIT_SET`); if the
    probe of the private API fails or :data:`PUBLIC_ENV` is 1, the node's executor
    (:data:`EXECUTOR`; the node must then be spun by an executor, as every node's ``main`` does).
    ``take`` is for one thread at a time.
    """

    wait: Callable[[int], None]
    take: Callable[[int], bytes | None]
    wake: Callable[[], None]

    def __init__(self, node: Node, subscriptions: Sequence[Subscription],
                 group: HotCallbackGroup, dds_thread: bool = False) -> None:
        subs = list(subscriptions)
        for s in subs:
            if s.callback_group is not group:
                raise ValueError(f"{s.topic_name}: a hot subscription must be created with the "
                                 f"HotCallbackGroup passed here")
        why = f"{PUBLIC_ENV}=1" if forced_public() else None
        self._receive: ReceivePath | None = None
        slower: str | None = None       # why the wait set serves what the DDS thread could
        if why is None and dds_thread and dds_thread_allowed():
            try:
                self._receive = ReceivePath(subs)
            except Exception as e:  # noqa: BLE001 - any failure of the probe: degrade, say why
                slower = f"the DDS-thread delivery failed its probe ({type(e).__name__}: {e})"
        if self._receive is not None:
            self.path = DDS_THREAD
            r = self._receive
            self.wait, self.take, self.wake = r.wait, r.take, r.wake
            _announce(node, self.path, None)
            return
        impl: _WaitSetPath | _ExecutorPath | None = None
        if why is None:
            try:
                impl = _WaitSetPath(node, subs, group)
            except Exception as e:  # noqa: BLE001 - any failure of the probe: degrade, say why
                why = f"the private rclpy API failed its probe ({type(e).__name__}: {e})"
        if isinstance(impl, _WaitSetPath):
            self.path = WAIT_SET
            self.wait, self.wake = impl.wait, impl.wake
            self.take = impl.take if not any(impl.early) else self._early_first(impl)
            why = slower
        else:
            pub = _ExecutorPath(node, subs)
            self.path = EXECUTOR
            self.wait, self.take, self.wake = pub.wait, pub.take, pub.wake
        _announce(node, self.path, why)

    def deliver(self, fn: Callable[[], None]) -> bool:
        """On the DDS-thread path, have ``fn`` (which must neither block nor raise) run in the
        DDS receive thread whenever a message arrives, and return True; else False."""
        if self._receive is None:
            return False
        self._receive.deliver(fn)
        return True

    def stop_delivery(self) -> None:
        if self._receive is not None:
            self._receive.stop_delivery()

    def _early_first(self, impl: _WaitSetPath) -> Callable[[int], bytes | None]:
        """``take`` that hands out the messages the probe took first, then steps aside."""
        early = impl.early

        def take(i: int) -> bytes | None:
            if early[i]:
                return early[i].popleft()
            if not any(early):
                self.take = impl.take
            return impl.take(i)

        return take


def _announce(node: Node, path: str, why: str | None) -> None:
    global _announced
    if _announced:
        return
    _announced = True
    if why is None:
        node.get_logger().info(f"hot subscriptions: {path}")
    else:
        node.get_logger().warning(f"hot subscriptions: {path}, slower, because {why}")


class HotRequests:
    """Work that the executor thread hands to a node's hot thread, to run between two steps: the
    hot thread alone then touches its state (the plant, the armed trial), with no lock in the
    step itself."""

    def __init__(self, hot: HotSubscriptions) -> None:
        self._hot = hot
        self._todo: list[tuple[dict[str, bool], Callable[[], None]]] = []
        self._lock = threading.Lock()

    def call(self, fn: Callable[[], Any], timeout: float = 5.0) -> Any:
        """Run ``fn`` in the hot thread and return its result; TimeoutError if that thread does
        not get to it within ``timeout`` s - and then it never runs (a reset reported as failed
        must not happen later). Re-raises what ``fn`` raised."""
        done = threading.Event()
        box: list[Any] = []
        err: list[BaseException] = []
        state = {"cancelled": False, "taken": False}

        def run() -> None:
            try:
                box.append(fn())
            except Exception as e:  # noqa: BLE001 - handed back to the caller
                err.append(e)
            finally:
                done.set()

        with self._lock:
            self._todo.append((state, run))
        self._hot.wake()
        if not done.wait(timeout):
            with self._lock:
                if not state["taken"]:          # not started: withdraw it
                    state["cancelled"] = True
                    raise TimeoutError("the node's step loop did not answer")
            done.wait()                         # it started just now: its outcome is the answer
        if err:
            raise err[0]
        return box[0] if box else None

    def run_pending(self) -> None:
        """In the hot thread: run what was handed over and not withdrawn (cheap when nothing was)."""
        if self._todo:
            with self._lock:
                todo, self._todo = self._todo, []
                live = [run for state, run in todo if not state["cancelled"]]
                for state, _ in todo:
                    state["taken"] = True           # a late timeout can no longer withdraw it
            for run in live:
                run()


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


class HotThread:
    """A node's hot loop in a thread of its own: 1 us timer slack, SCHED_FIFO at ``priority`` when
    permitted (0: normal scheduling) with the process's other threads one below, and a loop that
    raises takes the whole node down (``exit_code`` 1, SIGTERM to the process) - a driver or
    controller that stopped stepping must not look alive.

    ``serve``: the work a message calls for. On the DDS-thread path (:data:`DDS_THREAD`) the DDS
    receive thread runs it as the message arrives, if it gets :attr:`lock` at once; if the loop
    holds it, the loop is woken to do the work instead, so the DDS thread never waits. The loop
    must then hold :attr:`lock` around everything it does with the node's hot state."""

    def __init__(self, name: str, loop: Callable[[], None], subscriptions: HotSubscriptions,
                 logger: Any, serve: Callable[[], None] | None = None) -> None:
        self.name = name
        self._loop = loop
        self._subs = subscriptions
        self._logger = logger
        self._serve = serve
        self.lock = threading.Lock()
        self.stop = threading.Event()
        self.exit_code: int = ExitCode.DONE
        self.rt_priority = 0
        self._ready = threading.Event()
        self._priority = 0
        self._thread = threading.Thread(target=self._main, name=name, daemon=True)

    def start(self, priority: int) -> None:
        self._priority = priority
        self._thread.start()
        self._ready.wait(5.0)
        if self.rt_priority:
            fifo_other_threads(self.rt_priority - 1, self._logger,
                               keep=[self._thread.native_id or 0])
        if self._serve is not None:
            self._subs.deliver(self._from_dds)

    def _from_dds(self) -> None:
        if not self.lock.acquire(blocking=False):
            self._subs.wake()           # the loop holds it: it does this work next
            return
        try:
            if not self.stop.is_set():
                assert self._serve is not None
                self._serve()
        except Exception:  # noqa: BLE001 - report, then take the whole node down
            self._fail()
        finally:
            self.lock.release()

    def _main(self) -> None:
        lower_timer_slack()
        self.rt_priority = raise_priority(self._priority, self._logger)
        self._ready.set()
        try:
            self._loop()
        except Exception:  # noqa: BLE001 - report, then take the whole node down
            self._fail()

    def _fail(self) -> None:
        if not self.stop.is_set():
            self._logger.fatal(f"{self.name} failed:\n" + traceback.format_exc())
            self.exit_code = ExitCode.FAILED
            self.stop.set()
            os.kill(os.getpid(), signal.SIGTERM)

    def close(self) -> None:
        self._subs.stop_delivery()
        self.stop.set()
        self._subs.wake()
        self._thread.join(timeout=2.0)
