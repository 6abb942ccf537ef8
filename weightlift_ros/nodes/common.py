"""What every node of the graph shares (docs/interfaces.md): topic names, the QoS of each topic,
parameter descriptor helpers, the hot-path tools and a main helper that stops a node cleanly.

The hot path. A sample and its command cross two processes per 1 ms step; through rclpy's
executors that costs 250-600 us per round trip on this machine (docs/ros_performance.md). So each
node serves its one hot subscription from a dedicated thread that waits on its own rcl wait set
(:class:`HotSubscriptions`, outside every executor), takes the serialized bytes and reads only the
fields it needs (:func:`read_joint_state`, :func:`read_command`); hot messages are published as
preallocated CDR buffers patched in place (:class:`JointStateWriter`, :class:`CommandWriter`,
:class:`ClockWriter`). Services, parameters and slow timers stay on an ordinary executor.
"""

from __future__ import annotations

import ctypes
import math
import os
import signal
import struct
import sys
import threading
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

import numpy as np
import rclpy
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.callback_groups import CallbackGroup
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.subscription import Subscription

from ..model import FloatArray

# --- topic names (docs/interfaces.md) -------------------------------------------------------
JOINT_STATES = "/joint_states"
COMMANDS = "/effort_controller/commands"
CLOCK = "/clock"
DIAGNOSTICS = "/diagnostics"
MARKERS = "/arm/markers"
TRIAL_START = "/motor_program/trial_start"
TRIALS = "/learner/trials"
JOINT_NAMES = ("shoulder", "elbow", "wrist")
DRIVER_NODE = "arm_simulator"
CONTROLLER_NODE = "motor_program"
# The /diagnostics status names of the driver (docs/interfaces.md, "/diagnostics").
DRIVER_STATUS = "arm_simulator: driver"
DRIVER_EVENT = "arm_simulator: event"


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


# --- parameter descriptors ------------------------------------------------------------------
def float_descriptor(description: str, lo: float | None = None, hi: float | None = None,
                     read_only: bool = False) -> ParameterDescriptor:
    """A double parameter; with a range, rclpy itself rejects a value outside [lo, hi] with a
    reason that names the parameter and both bounds."""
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
    """rclpy checks no range on arrays: the node's on-set callback does (say the range in
    ``description``)."""
    return ParameterDescriptor(type=ParameterType.PARAMETER_DOUBLE_ARRAY,
                               description=description, read_only=read_only)


def rejected(reason: str) -> SetParametersResult:
    return SetParametersResult(successful=False, reason=reason)


def accepted() -> SetParametersResult:
    return SetParametersResult(successful=True, reason="")


def range_error(name: str, value: float, lo: float, hi: float, unit: str = "") -> str | None:
    """None if ``value`` is finite and in [lo, hi], else a reason naming the field and range."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
            or not lo <= value <= hi:
        u = f" {unit}" if unit else ""
        return f"{name}: {value!r} is outside the allowed range [{lo:g}, {hi:g}]{u}"
    return None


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


# CDR (little endian, the only encoding rmw_fastrtps produces on x86/arm) of the hot messages.
_ENCAPSULATION = b"\x00\x01\x00\x00"


def _align(off: int, n: int) -> int:
    """Offset ``off`` (counted from the start of the buffer, after which 4 bytes of
    encapsulation come) aligned to ``n`` bytes of the CDR stream."""
    rel = off - 4
    return 4 + ((rel + n - 1) // n) * n


class JointStateWriter:
    """A serialized sensor_msgs/JointState with fixed names and three of each array, patched in
    place: ``position``, ``velocity`` and ``effort`` are numpy views into the buffer."""

    def __init__(self, names: Sequence[str] = JOINT_NAMES, frame_id: str = "") -> None:
        parts = bytearray(_ENCAPSULATION)
        parts += b"\x00" * 8                                    # stamp
        fid = frame_id.encode() + b"\x00"
        parts += struct.pack("<I", len(fid)) + fid
        parts += b"\x00" * (_align(len(parts), 4) - len(parts))
        parts += struct.pack("<I", len(names))
        for n in names:
            parts += b"\x00" * (_align(len(parts), 4) - len(parts))
            s = n.encode() + b"\x00"
            parts += struct.pack("<I", len(s)) + s
        offsets = []
        for _ in range(3):
            parts += b"\x00" * (_align(len(parts), 4) - len(parts))
            parts += struct.pack("<I", len(names))
            parts += b"\x00" * (_align(len(parts), 8) - len(parts))
            offsets.append(len(parts))
            parts += b"\x00" * (8 * len(names))
        self.buf = parts
        k = len(names)
        self.position: FloatArray = np.ndarray((k,), "<f8", buffer=self.buf, offset=offsets[0])
        self.velocity: FloatArray = np.ndarray((k,), "<f8", buffer=self.buf, offset=offsets[1])
        self.effort: FloatArray = np.ndarray((k,), "<f8", buffer=self.buf, offset=offsets[2])

    def set_stamp(self, stamp_ns: int) -> None:
        struct.pack_into("<iI", self.buf, 4, stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000)

    def serialized(self) -> bytes:
        return bytes(self.buf)


class ClockWriter:
    """A serialized rosgraph_msgs/Clock."""

    def __init__(self) -> None:
        self.buf = bytearray(_ENCAPSULATION + b"\x00" * 8)

    def serialized(self, stamp_ns: int) -> bytes:
        struct.pack_into("<iI", self.buf, 4, stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000)
        return bytes(self.buf)


class CommandWriter:
    """A serialized std_msgs/Float64MultiArray with an empty layout and 3 values (``data``)."""

    def __init__(self, n: int = 3) -> None:
        # dim count 0, data_offset 0, data count n, 4 bytes of padding, then the doubles.
        self.buf = bytearray(_ENCAPSULATION + struct.pack("<III", 0, 0, n) + b"\x00" * 4
                             + b"\x00" * (8 * n))
        self.data: FloatArray = np.ndarray((n,), "<f8", buffer=self.buf, offset=20)

    def serialized(self) -> bytes:
        return bytes(self.buf)


class CdrError(ValueError):
    """A serialized message that is not what its type says (truncated, wrong encoding)."""


def _u32(b: bytes, off: int) -> int:
    if off + 4 > len(b):
        raise CdrError("truncated message")
    v: int = struct.unpack_from("<I", b, off)[0]
    return v


def _string_end(b: bytes, off: int) -> int:
    off = _align(off, 4)
    n = _u32(b, off)
    end = off + 4 + n
    if end > len(b):
        raise CdrError("truncated string")
    return end


def _doubles(b: bytes, off: int) -> tuple[int, int, int]:
    """(offset of the values, count, offset after) of a sequence<double> at ``off``."""
    off = _align(off, 4)
    n = _u32(b, off)
    off += 4
    if n:
        off = _align(off, 8)
    end = off + 8 * n
    if end > len(b):
        raise CdrError("truncated sequence")
    return off, n, end


def read_command(b: bytes) -> FloatArray:
    """``data`` of a serialized std_msgs/Float64MultiArray (a read-only view). The layout's
    dimensions are skipped, as ros2_control's forward command controller does."""
    if len(b) >= 44 and b[:16] == b"\x00\x01\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00\x03\x00\x00\x00":
        return np.frombuffer(b, "<f8", 3, 20)
    if len(b) < 16 or b[:2] != b"\x00\x01":
        raise CdrError("not little-endian CDR")
    off = 4
    ndim = _u32(b, off)
    off += 4
    for _ in range(ndim):
        off = _string_end(b, off)                  # label
        off = _align(off, 4) + 8                   # size, stride
    off = _align(off, 4) + 4                       # data_offset
    start, n, _ = _doubles(b, off)
    return np.frombuffer(b, "<f8", n, start)


class JointStateReader:
    """Reads stamp, position, velocity and effort of serialized sensor_msgs/JointState samples.

    A driver sends the same names and array sizes every time, so the byte offsets are worked out
    once per layout (keyed by the bytes between the stamp and the first value) and then each
    sample is only sliced. ``order`` maps the message's joints onto ``names``: a driver may list
    its joints in any order, but it must list these three."""

    def __init__(self, names: Sequence[str] = JOINT_NAMES) -> None:
        self.names = tuple(names)
        self._key: bytes | None = None
        self._len = -1
        self._offsets = (0, 0, 0)
        self._n = (0, 0, 0)
        self._order: np.ndarray | None = None
        self._regular = False
        n = len(self.names)
        # position, velocity and effort in one block as laid out by CDR when each array holds n
        # doubles: n values, then 8 bytes (the next count and its padding), and so on.
        self._block = np.zeros(3 * n + 2)
        self.q: FloatArray = self._block[0:n]
        self.qd: FloatArray = self._block[n + 1:2 * n + 1]
        self.effort: FloatArray = self._block[2 * n + 2:3 * n + 2]

    def _layout(self, b: bytes) -> None:
        if len(b) < 16 or b[:2] != b"\x00\x01":
            raise CdrError("not little-endian CDR")
        off = _string_end(b, 12)                   # header.frame_id
        off = _align(off, 4)
        count = _u32(b, off)
        off += 4
        names = []
        for _ in range(count):
            end = _string_end(b, off)
            start = _align(off, 4) + 4
            names.append(b[start:end - 1].decode(errors="replace"))
            off = end
        p, np_, off = _doubles(b, off)
        v, nv, off = _doubles(b, off)
        e, ne, off = _doubles(b, off)
        if sorted(names) != sorted(self.names) or np_ != len(names) or nv != len(names):
            raise CdrError(f"joint_states: expected position and velocity of joints "
                           f"{list(self.names)}, got names {names}, {np_} positions, "
                           f"{nv} velocities")
        if ne not in (0, len(names)):
            raise CdrError(f"joint_states: expected 0 or {len(names)} efforts, got {ne}")
        order = [names.index(n) for n in self.names]
        self._order = None if order == list(range(len(names))) else np.array(order)
        self._offsets = (p, v, e)
        self._n = (np_, nv, ne)
        self._key = b[12:p]
        self._len = len(b)
        n = len(names)
        self._regular = (self._order is None and ne == n and v == p + 8 * n + 8
                         and e == v + 8 * n + 8)

    def read(self, b: bytes) -> int:
        """Fill ``q``, ``qd`` and ``effort`` (zeros if the driver sends none) from a serialized
        sample; returns its stamp in ns. Raises :class:`CdrError` for a malformed sample."""
        if len(b) != self._len or self._key is None or b[12:self._offsets[0]] != self._key:
            self._layout(b)
        sec, nsec = struct.unpack_from("<iI", b, 4)
        if self._regular:
            self._block[:] = np.frombuffer(b, "<f8", self._block.size, self._offsets[0])
            return int(sec) * 1_000_000_000 + int(nsec)
        p, v, e = self._offsets
        n = len(self.names)
        order = slice(None) if self._order is None else self._order
        self.q[:] = np.frombuffer(b, "<f8", n, p)[order]
        self.qd[:] = np.frombuffer(b, "<f8", n, v)[order]
        if self._n[2]:
            self.effort[:] = np.frombuffer(b, "<f8", n, e)[order]
        else:
            self.effort[:] = 0.0
        return int(sec) * 1_000_000_000 + int(nsec)


def read_header_stamp(b: bytes) -> int:
    """The stamp (ns) of a serialized message that starts with a std_msgs/Header."""
    if len(b) < 12:
        raise CdrError("truncated message")
    sec, nsec = struct.unpack_from("<iI", b, 4)
    return int(sec) * 1_000_000_000 + int(nsec)


# --- main helper ----------------------------------------------------------------------------
N = TypeVar("N", bound=Node)


class StartupError(Exception):
    """A node cannot start (bad parameter from a file or the command line): one line, exit 2."""


def run_node(node_cls: Callable[..., N], args: list[str] | None = None,
             executor_factory: Callable[[], Any] | None = None, **kwargs: Any) -> int:
    """Init rclpy, build the node, spin it until SIGINT/SIGTERM, then stop the node's own threads
    (its ``close()``, if it has one), destroy it and shut down. Returns the exit code: 0 after a
    signal, 2 for a :class:`StartupError` (its message printed on one line)."""
    argv = sys.argv if args is None else args
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()

    def _on_signal(signum: int, _frame: object) -> None:
        stop.set()

    signal.signal(signal.SIGINT, _on_signal)
    signal.signal(signal.SIGTERM, _on_signal)
    executor = (executor_factory or SingleThreadedExecutor)()
    node: N | None = None
    code = 0
    try:
        node = node_cls(**kwargs)
        executor.add_node(node)
        while not stop.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=0.25)
    except StartupError as e:
        print(f"error: {e}", file=sys.stderr, flush=True)
        code = 2
    except ParameterException as e:       # a value from a params file or -p out of its range
        print(f"error: {e}", file=sys.stderr, flush=True)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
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
            # A node whose own thread failed sets exit_code (and signals the process).
            code = code or int(getattr(node, "exit_code", 0))
        try:
            executor.shutdown(timeout_sec=1.0)
        except Exception:  # noqa: BLE001
            pass
        rclpy.try_shutdown()
    return code
