"""The hot subscriptions' implementations (nodes/hot.py) in this process's real rclpy: the
probe of the private API picks the public fallback when what it needs is missing or broken (or
when forced), and each path delivers the same bytes in the same order, wakes on ``wake()``, and
loses no transient-local message to the probe; the DDS-thread delivery (nodes/receive.py) runs
its function in a thread Python did not start, for messages from another process, falls back to
the wait set when its probe fails or ``WEIGHTLIFT_DDS_THREAD`` is not 1, and calls no more
once stopped. (The lockstep graph on each path: test_lockstep_equality.py.)"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import pytest

from test.support.procs import Processes
from weightlift_ros.nodes.errors import StartupError

pytestmark = [pytest.mark.ros]

TOPIC = "/hot_fallback_test"


@dataclass
class Rig:
    """A node on its own context, spun by an executor thread, with a publisher on TOPIC."""

    rclpy: Any
    context: Any
    node: Any
    executor: Any
    pub: Any
    stop: threading.Event
    thread: threading.Thread

    def subscribe(self, settle: bool = False, dds_thread: bool = False) -> Any:
        """Hot subscriptions on TOPIC; with ``settle``, built only once the subscription has
        matched the publisher and had a moment to receive what it holds (so that the probe of
        the private path finds messages to take)."""
        from rclpy.qos import DurabilityPolicy, QoSProfile
        from std_msgs.msg import Header

        from weightlift_ros.nodes import hot

        group = hot.HotCallbackGroup()
        latched = QoSProfile(depth=1000, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        sub = self.node.create_subscription(Header, TOPIC, lambda _m: None, latched, raw=True,
                                            callback_group=group)
        if settle:
            _wait_matched(self)
            time.sleep(0.5)
        return hot.HotSubscriptions(self.node, [sub], group, dds_thread=dds_thread)


@pytest.fixture
def rig(ros_domain: int) -> Iterator[Rig]:
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy, QoSProfile
    from std_msgs.msg import Header

    context = Context()
    rclpy.init(context=context, domain_id=ros_domain)
    node = rclpy.create_node("hot_fallback_test", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    latched = QoSProfile(depth=1000, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    pub = node.create_publisher(Header, TOPIC, latched)
    stop = threading.Event()

    def spin() -> None:
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.05)

    thread = threading.Thread(target=spin, daemon=True)
    r = Rig(rclpy, context, node, executor, pub, stop, thread)
    try:
        yield r
    finally:
        stop.set()
        if thread.is_alive():
            thread.join(2.0)
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def _publish(rig: Rig, stamps: range) -> list[bytes]:
    from rclpy.serialization import serialize_message
    from std_msgs.msg import Header

    sent = []
    for k in stamps:
        m = Header(frame_id=f"m{k}")
        m.stamp.nanosec = k
        rig.pub.publish(m)
        sent.append(bytes(serialize_message(m)))
    return sent


def _take_all(hs: Any, n: int, timeout: float = 20.0) -> list[bytes]:
    got: list[bytes] = []
    deadline = time.monotonic() + timeout
    while len(got) < n and time.monotonic() < deadline:
        hs.wait(50_000_000)
        while (b := hs.take(0)) is not None:
            got.append(b)
    return got


def _same_messages(got: list[bytes], sent: list[bytes]) -> None:
    """Equal as messages: the CDR padding bytes rclpy leaves are not part of the message."""
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import Header

    assert [deserialize_message(b, Header) for b in got] == [deserialize_message(b, Header) for b in sent]


def _wait_matched(rig: Rig) -> None:
    deadline = time.monotonic() + 20
    while rig.pub.get_subscription_count() == 0:
        assert time.monotonic() < deadline, "the subscription never matched"
        time.sleep(0.01)


@pytest.mark.parametrize("force", ["0", "1", "dds"])
def test_every_path_delivers_the_same_messages_in_order(rig: Rig, force: str,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    """(Publisher and subscription in one process: Fast DDS delivers in the publishing thread, so
    the DDS-thread path only wakes the waiter here, which takes.)"""
    from weightlift_ros.nodes import hot

    monkeypatch.setenv(hot.PUBLIC_ENV, "0" if force == "dds" else force)
    monkeypatch.setenv(hot.DDS_THREAD_ENV, "1")     # asked for by the "dds" case alone
    early = _publish(rig, range(3))            # latched before the subscription exists
    hs = rig.subscribe(settle=True, dds_thread=force == "dds")
    assert hs.path == {"0": hot.WAIT_SET, "1": hot.EXECUTOR, "dds": hot.DDS_THREAD}[force]
    rig.thread.start()
    _wait_matched(rig)
    got = _take_all(hs, 3)
    later = _publish(rig, range(3, 203))
    got += _take_all(hs, 200)
    _same_messages(got, early + later)
    assert hs.take(0) is None
    # wake() from another thread ends a wait that no message would end.
    waiter = threading.Thread(target=hs.wait, args=(-1,), daemon=True)
    waiter.start()
    hs.wake()
    waiter.join(30.0)
    assert not waiter.is_alive(), "wake() did not end the wait"
    assert hs.take(0) is None


@pytest.mark.parametrize("breakage", ["no WaitSet", "WaitSet signature", "wait set ignores guard"])
def test_the_probe_picks_the_fallback_when_the_private_api_is_broken(
        rig: Rig, breakage: str, monkeypatch: pytest.MonkeyPatch) -> None:
    from rclpy.impl.implementation_singleton import rclpy_implementation

    from weightlift_ros.nodes import hot

    monkeypatch.delenv(hot.PUBLIC_ENV, raising=False)
    real = rclpy_implementation.WaitSet

    class NoGuard:
        """A wait set that never reports the guard ready (what a broken wake() would be)."""

        def __init__(self, *a: Any) -> None:
            self._ws = real(*a)

        def __getattr__(self, name: str) -> Any:
            return getattr(self._ws, name)

        def is_ready(self, kind: str, i: int) -> bool:
            return False

    guards = len(list(rig.node.guards))
    with monkeypatch.context() as m:           # rclpy's own executor uses WaitSet: undo at once
        if breakage == "no WaitSet":
            m.delattr(rclpy_implementation, "WaitSet")
        elif breakage == "WaitSet signature":
            m.setattr(rclpy_implementation, "WaitSet", lambda *a: real(*a[:-1]))
        else:
            m.setattr(rclpy_implementation, "WaitSet", NoGuard)
        hs = rig.subscribe()
    assert hs.path == hot.EXECUTOR
    assert len(list(rig.node.guards)) == guards      # the probe's guard condition was destroyed
    rig.thread.start()
    _wait_matched(rig)
    sent = _publish(rig, range(20))
    _same_messages(_take_all(hs, 20), sent)


PUBLISHER = f"""
import time
import rclpy
from rclpy.qos import DurabilityPolicy, QoSProfile
from std_msgs.msg import Header
rclpy.init()
node = rclpy.create_node("hot_fallback_publisher")
pub = node.create_publisher(Header, "{TOPIC}",
                            QoSProfile(depth=1000, durability=DurabilityPolicy.TRANSIENT_LOCAL))
while pub.get_subscription_count() < 1:
    time.sleep(0.01)
time.sleep(0.5)
for k in range(300):
    m = Header(frame_id=f"m{{k}}")
    m.stamp.nanosec = k
    pub.publish(m)
    if k % 50 == 49:
        time.sleep(0.01)
print("published", flush=True)
time.sleep(60)
"""


def test_the_dds_thread_serves_messages_from_another_process(
        rig: Rig, processes: Processes, monkeypatch: pytest.MonkeyPatch) -> None:
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import Header

    from weightlift_ros.nodes import hot

    monkeypatch.delenv(hot.PUBLIC_ENV, raising=False)
    monkeypatch.delenv(hot.DDS_THREAD_ENV, raising=False)     # the default
    hs = rig.subscribe(dds_thread=True)
    assert hs.path == hot.DDS_THREAD
    got: list[int] = []
    threads: set[int] = set()

    def serve() -> None:
        threads.add(threading.get_ident())
        while (b := hs.take(0)) is not None:
            got.append(deserialize_message(b, Header).stamp.nanosec)

    assert hs.deliver(serve)
    rig.thread.start()
    processes.start("publisher", [sys.executable, "-c", PUBLISHER])
    deadline = time.monotonic() + 60
    while len(got) < 300 and time.monotonic() < deadline:
        hs.wait(50_000_000)         # the waiter takes nothing: the DDS thread must
    assert got == list(range(300))
    python = {t.ident for t in threading.enumerate()}
    assert threads and not threads & python, "served in a thread Python started"
    # Once stopped, nothing more is delivered: what arrives is left for the waiter's take.
    hs.stop_delivery()
    n = len(got)
    processes.start("publisher2", [sys.executable, "-c", PUBLISHER.replace("publisher\"", "publisher2\"")])
    later: list[int] = []
    deadline = time.monotonic() + 60
    while len(later) < 300 and time.monotonic() < deadline:
        hs.wait(50_000_000)
        while (b := hs.take(0)) is not None:
            later.append(deserialize_message(b, Header).stamp.nanosec)
    assert len(got) == n and sorted(set(later)) == list(range(300))


@pytest.mark.parametrize("why", ["WEIGHTLIFT_DDS_THREAD=0", "no librcl"])
def test_the_dds_thread_falls_back_to_the_wait_set(rig: Rig, why: str,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    from weightlift_ros.nodes import hot, receive

    monkeypatch.delenv(hot.PUBLIC_ENV, raising=False)
    if why == "no librcl":
        def missing(name: str) -> Any:
            raise OSError(f"{name} is not loaded in this process")
        monkeypatch.setattr(receive, "loaded", missing)
        monkeypatch.setenv(hot.DDS_THREAD_ENV, "1")
    else:
        monkeypatch.setenv(hot.DDS_THREAD_ENV, "0")
    hs = rig.subscribe(dds_thread=True)
    assert hs.path == hot.WAIT_SET
    assert not hs.deliver(lambda: None)
    rig.thread.start()
    _wait_matched(rig)
    sent = _publish(rig, range(20))
    _same_messages(_take_all(hs, 20), sent)


def test_an_unknown_force_value_is_refused(rig: Rig, monkeypatch: pytest.MonkeyPatch) -> None:
    from weightlift_ros.nodes import hot

    monkeypatch.setenv(hot.PUBLIC_ENV, "yes")
    with pytest.raises(StartupError, match=r"WEIGHTLIFT_RCLPY_PUBLIC: 'yes' is not one of 0, 1"):
        rig.subscribe()


def test_a_hot_subscription_must_be_in_the_hot_group(rig: Rig) -> None:
    from std_msgs.msg import Header

    from weightlift_ros.nodes import hot

    sub = rig.node.create_subscription(Header, TOPIC, lambda _m: None, 10, raw=True)
    with pytest.raises(ValueError, match="HotCallbackGroup"):
        hot.HotSubscriptions(rig.node, [sub], hot.HotCallbackGroup())


class _NoLoop:
    """A hot-subscriptions stand-in whose loop never comes: only wake() is used by HotRequests."""

    def wake(self) -> None:
        pass


def test_a_request_that_timed_out_never_runs_later() -> None:
    """A reset reported as failed (the step loop did not answer in time) must not happen when the
    loop comes back: the timed-out request is withdrawn."""
    from weightlift_ros.nodes.hot import HotRequests

    req = HotRequests(_NoLoop())  # type: ignore[arg-type]
    ran: list[str] = []
    with pytest.raises(TimeoutError):
        req.call(lambda: ran.append("late"), timeout=0.01)
    got: list[int] = []

    def answered() -> int:
        got.append(1)
        return 7

    import threading

    t = threading.Thread(target=lambda: got.append(req.call(answered, timeout=10.0)))
    t.start()
    while not req._todo:                  # the second request is queued
        pass
    req.run_pending()                     # the loop comes back
    t.join(5.0)
    assert ran == [] and got == [1, 7]
