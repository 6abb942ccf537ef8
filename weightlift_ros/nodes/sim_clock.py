"""The driver's ``/clock``, written only while it has a reader.

A write per lockstep step costs about 40 us of a round trip (docs/ros_performance.md), and a
lockstep graph rarely has a reader of ``/clock``. The readers are counted every ``RECOUNT``
samples and whenever one matches (a publisher event). Between steps, when nothing was written
for ``IDLE_NS``, the newest stamp goes out again: a new reader of an idle driver gets the time at
once (and again at the next idle wake, should the first write have reached it before its side of
discovery was done), and never a time older than one it had.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from rclpy.event_handler import PublisherEventCallbacks, UnsupportedEventTypeError
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg

from weightlift_ros.nodes import qos
from weightlift_ros.rosio import cdr, contract

RECOUNT = 500           # samples between two counts of /clock's readers (a count is a few us)
IDLE_NS = 100_000_000   # an idle driver's newest stamp again on /clock after this long


class SimClock:
    """``/clock`` of a driver node; ``wake`` is called (from the executor) when a reader came or
    went, so that an idle step loop counts again at once."""

    def __init__(self, node: Node, wake: Callable[[], None]) -> None:
        self._wake = wake
        self._writer = cdr.ClockWriter()
        self._readers = 0
        self._recount = 0               # samples until the next count (<= 0: count now)
        self._sent = 0                  # monotonic ns of the last idle write
        topic = contract.relative(contract.CLOCK)
        try:
            self.pub: Any = node.create_publisher(ClockMsg, topic, qos.CLOCK_QOS,
                                                  event_callbacks=PublisherEventCallbacks(
                                                      matched=self._matched))
        except UnsupportedEventTypeError:   # an RMW without it: the periodic count alone
            self.pub = node.create_publisher(ClockMsg, topic, qos.CLOCK_QOS)

    def _matched(self, _info: Any) -> None:
        self._recount = 0
        self._wake()

    def _count(self) -> None:
        self._recount = RECOUNT
        self._readers = self.pub.get_subscription_count()

    def sample(self, stamp_ns: int) -> None:
        """(hot loop) The stamp of the sample just written, if anyone reads it."""
        self._recount -= 1
        if self._recount <= 0:
            self._count()
        if self._readers:
            self.pub.publish(self._writer.serialized(stamp_ns))

    def idle(self, stamp_ns: int, last_publish_ns: int) -> None:
        """(hot loop, between steps) The newest stamp again if nothing was written for IDLE_NS:
        an idle lockstep driver may not step for a long time."""
        if self._recount <= 0:
            self._count()
        now = time.monotonic_ns()
        if self._readers and now - max(last_publish_ns, self._sent) >= IDLE_NS:
            self._sent = now
            self.pub.publish(self._writer.serialized(stamp_ns))
