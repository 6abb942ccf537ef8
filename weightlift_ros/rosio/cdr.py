"""Little-endian CDR of the hot messages without building message objects: preallocated writers
patched in place, and readers that slice only the fields they need.

This module is the one place that knows the byte layouts of sensor_msgs/JointState,
std_msgs/Float64MultiArray, std_msgs/Header and rosgraph_msgs/Clock. rosbags' and rclpy's
(de)serialisation are its oracles (test/test_cdr.py, test/test_bag.py).
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from weightlift_ros.model.units import FloatArray
from weightlift_ros.model.world import JOINTS
from weightlift_ros.rosio.errors import CdrError

# --- CDR primitives -------------------------------------------------------------------------
# Encapsulation CDR_LE, no options: rmw_fastrtps produces little-endian CDR on x86 and arm, and
# so does rosbag2; a big-endian peer is refused with a message rather than read as garbage.
_ENCAPSULATION = b"\x00\x01\x00\x00"
_ENCAPSULATIONS = {b"\x00\x00": "big-endian CDR", b"\x00\x02": "big-endian parameter-list CDR",
                   b"\x00\x03": "parameter-list CDR", b"\x00\x06": "big-endian XCDR2",
                   b"\x00\x07": "XCDR2"}
_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
_STAMP_OFFSET = 4          # a Header (or Clock) starts the stream: sec, nanosec


def _align(off: int, n: int) -> int:
    """Buffer offset ``off`` aligned to ``n`` bytes of the CDR stream (CDR aligns relative to
    the end of the 4-byte encapsulation header, not to the start of the buffer)."""
    rel = off - 4
    return 4 + ((rel + n - 1) // n) * n


def _check_encapsulation(b: bytes, what: str) -> None:
    if len(b) < 4:
        raise _truncated(b, f"{what} encapsulation", 4)
    if b[:2] != b"\x00\x01":
        kind = _ENCAPSULATIONS.get(bytes(b[:2]), f"unknown encapsulation 0x{bytes(b[:2]).hex()}")
        raise CdrError(f"{what}: {kind} is not supported; expected little-endian CDR (0x0001)")


def _truncated(b: bytes, what: str, end: int) -> CdrError:
    return CdrError(f"{what}: truncated (the message has {len(b)} bytes, the field needs {end})")


def _u32(b: bytes, off: int, what: str) -> int:
    if off + 4 > len(b):
        raise _truncated(b, what, off + 4)
    v: int = _U32.unpack_from(b, off)[0]
    return v


def _string_end(b: bytes, off: int, what: str) -> int:
    """Offset after the CDR string at ``off`` (length, bytes with the NUL)."""
    off = _align(off, 4)
    end = off + 4 + _u32(b, off, what)
    if end > len(b):
        raise _truncated(b, what, end)
    return end


def _doubles(b: bytes, off: int, what: str) -> tuple[int, int, int]:
    """(offset of the values, count, offset after) of the sequence<double> at ``off``."""
    off = _align(off, 4)
    n = _u32(b, off, what)
    off += 4
    if n:
        off = _align(off, 8)
    end = off + 8 * n
    if end > len(b):
        raise _truncated(b, what, end)
    return off, n, end


def _put_stamp(buf: bytearray, stamp_ns: int) -> None:
    _STAMP.pack_into(buf, _STAMP_OFFSET, stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000)


def read_header_stamp(b: bytes) -> int:
    """The stamp (ns) of a serialized message that starts with a std_msgs/Header."""
    if len(b) < 12:
        raise _truncated(b, "Header stamp", 12)
    sec, nsec = _STAMP.unpack_from(b, _STAMP_OFFSET)
    return int(sec) * 1_000_000_000 + int(nsec)


# --- writers --------------------------------------------------------------------------------
class JointStateWriter:
    """A serialized sensor_msgs/JointState with fixed names and three of each array, patched in
    place: ``position``, ``velocity`` and ``effort`` are numpy views into the buffer."""

    def __init__(self, names: Sequence[str], frame_id: str = "") -> None:
        parts = bytearray(_ENCAPSULATION)

        def pad(n: int) -> None:
            parts.extend(b"\x00" * (_align(len(parts), n) - len(parts)))

        def string(s: str) -> None:
            pad(4)
            raw = s.encode() + b"\x00"
            parts.extend(_U32.pack(len(raw)) + raw)

        parts += b"\x00" * 8                                    # stamp
        string(frame_id)
        pad(4)
        parts += _U32.pack(len(names))
        for n in names:
            string(n)
        offsets = []
        for _ in range(3):
            pad(4)
            parts += _U32.pack(len(names))
            pad(8)
            offsets.append(len(parts))
            parts += b"\x00" * (8 * len(names))
        self.buf = parts
        k = len(names)
        self.position: FloatArray = np.ndarray((k,), "<f8", buffer=self.buf, offset=offsets[0])
        self.velocity: FloatArray = np.ndarray((k,), "<f8", buffer=self.buf, offset=offsets[1])
        self.effort: FloatArray = np.ndarray((k,), "<f8", buffer=self.buf, offset=offsets[2])

    def set_stamp(self, stamp_ns: int) -> None:
        _put_stamp(self.buf, stamp_ns)

    def serialized(self) -> bytes:
        return bytes(self.buf)


class ClockWriter:
    """A serialized rosgraph_msgs/Clock."""

    def __init__(self) -> None:
        self.buf = bytearray(_ENCAPSULATION + b"\x00" * 8)

    def serialized(self, stamp_ns: int) -> bytes:
        _put_stamp(self.buf, stamp_ns)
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


# --- readers --------------------------------------------------------------------------------
# What CommandWriter (and rclpy, for an empty layout and 3 values) produces: read without a walk.
_COMMAND_PREFIX = _ENCAPSULATION + struct.pack("<III", 0, 0, 3)


def read_command(b: bytes) -> FloatArray:
    """``data`` of a serialized std_msgs/Float64MultiArray (a read-only view). The layout's
    dimensions are skipped, as ros2_control's forward command controller does."""
    if len(b) >= 44 and b[:16] == _COMMAND_PREFIX:
        return np.frombuffer(b, "<f8", 3, 20)
    _check_encapsulation(b, "Float64MultiArray")
    off = 4
    ndim = _u32(b, off, "Float64MultiArray layout.dim")
    off += 4
    for _ in range(ndim):
        off = _string_end(b, off, "Float64MultiArray layout.dim.label")
        off = _align(off, 4) + 8                   # size, stride
    off = _align(off, 4) + 4                       # data_offset
    start, n, _ = _doubles(b, off, "Float64MultiArray data")
    return np.frombuffer(b, "<f8", n, start)


@dataclass(frozen=True)
class JointStateLayout:
    """Where the fields of one serialized sensor_msgs/JointState lie: its joint names, and the
    byte offset and count of ``position``, ``velocity`` and ``effort``. Any names and counts."""

    names: tuple[str, ...]
    offsets: tuple[int, int, int]
    counts: tuple[int, int, int]

    @classmethod
    def of(cls, b: bytes) -> JointStateLayout:
        """The layout of ``b``; :class:`CdrError` (naming the field) if ``b`` is not a
        little-endian CDR JointState or is cut short."""
        _check_encapsulation(b, "JointState")
        if len(b) < 12:
            raise _truncated(b, "JointState header.stamp", 12)
        off = _string_end(b, 12, "JointState header.frame_id")
        off = _align(off, 4)
        count = _u32(b, off, "JointState name")
        off += 4
        names = []
        for _ in range(count):
            end = _string_end(b, off, "JointState name")
            start = _align(off, 4) + 4
            names.append(bytes(b[start:end - 1]).decode(errors="replace"))
            off = end
        p, n_p, off = _doubles(b, off, "JointState position")
        v, n_v, off = _doubles(b, off, "JointState velocity")
        e, n_e, off = _doubles(b, off, "JointState effort")
        return cls(tuple(names), (p, v, e), (n_p, n_v, n_e))

    def arrays(self, b: bytes) -> tuple[FloatArray, FloatArray, FloatArray]:
        """position, velocity and effort of ``b`` (a message of this layout) as read-only views."""
        p, v, e = (np.frombuffer(b, "<f8", n, off)
                   for off, n in zip(self.offsets, self.counts, strict=True))
        return p, v, e


class JointStateReader:
    """The JointState decoder: reads stamp, position, velocity and effort of serialized
    sensor_msgs/JointState samples into ``q``, ``qd`` and ``effort`` (reused arrays).

    A driver sends the same names and array sizes every time, so the layout is worked out once
    (:class:`JointStateLayout`, keyed by the bytes between the stamp and the first value) and then
    each sample is only sliced. ``names`` are the joints in the order wanted: a driver may list its
    joints in any order, but it must list these; ``None`` takes the message's own names and order
    (the arm's ``JOINTS`` of them). Efforts are optional (zeros if the driver sends none) unless
    ``require_effort``. Anything else is a :class:`CdrError`."""

    def __init__(self, names: Sequence[str] | None, *,
                 require_effort: bool = False) -> None:
        self.names = None if names is None else tuple(names)
        self.require_effort = require_effort
        self._key: bytes | None = None
        self._len = -1
        self._offsets = (0, 0, 0)
        self._has_effort = False
        self._order: np.ndarray | None = None
        self._regular = False
        n = JOINTS if self.names is None else len(self.names)
        self._n = n
        # position, velocity and effort in one block as laid out by CDR when each array holds n
        # doubles: n values, then 8 bytes (the next count and its padding), and so on.
        self._block = np.zeros(3 * n + 2)
        self.q: FloatArray = self._block[0:n]
        self.qd: FloatArray = self._block[n + 1:2 * n + 1]
        self.effort: FloatArray = self._block[2 * n + 2:3 * n + 2]

    def _layout(self, b: bytes) -> None:
        lay = JointStateLayout.of(b)
        names, (p, v, e), (n_p, n_v, n_e) = lay.names, lay.offsets, lay.counts
        n = self._n
        want = list(names) if self.names is None else list(self.names)
        efforts = f"{n}" if self.require_effort else f"0 or {n}"
        if (len(names) != n or sorted(names) != sorted(want) or n_p != n or n_v != n
                or n_e not in ((n,) if self.require_effort else (0, n))):
            joints = f"{n} joints" if self.names is None else f"joints {want}"
            raise CdrError(f"JointState: expected names, positions and velocities of {joints} and "
                           f"{efforts} efforts, got names {list(names)}, {n_p} positions, "
                           f"{n_v} velocities, {n_e} efforts")
        order = [names.index(j) for j in want]
        self._order = None if order == list(range(n)) else np.array(order)
        self._offsets = (p, v, e)
        self._has_effort = n_e > 0
        self._key = bytes(b[12:p])
        self._len = len(b)
        self._regular = (self._order is None and n_e == n and v == p + 8 * n + 8
                         and e == v + 8 * n + 8)

    def read(self, b: bytes) -> int:
        """Fill ``q``, ``qd`` and ``effort`` from a serialized sample; returns its stamp in ns.
        Raises :class:`CdrError` for a malformed sample."""
        # Same length and the same bytes from frame_id to the first value: the same layout (a
        # big-endian sample differs in those bytes: its counts are byte-swapped).
        if len(b) != self._len or self._key is None or b[12:self._offsets[0]] != self._key:
            self._layout(b)
        sec, nsec = _STAMP.unpack_from(b, _STAMP_OFFSET)
        if self._regular:
            self._block[:] = np.frombuffer(b, "<f8", self._block.size, self._offsets[0])
            return int(sec) * 1_000_000_000 + int(nsec)
        p, v, e = self._offsets
        n = self._n
        order = slice(None) if self._order is None else self._order
        self.q[:] = np.frombuffer(b, "<f8", n, p)[order]
        self.qd[:] = np.frombuffer(b, "<f8", n, v)[order]
        if self._has_effort:
            self.effort[:] = np.frombuffer(b, "<f8", n, e)[order]
        else:
            self.effort[:] = 0.0
        return int(sec) * 1_000_000_000 + int(nsec)

    def sample(self, b: bytes) -> tuple[int, FloatArray, FloatArray, FloatArray]:
        """(stamp ns, q, qd, effort) of a serialized sample, as copies that outlive the next read."""
        stamp = self.read(b)
        return stamp, self.q.copy(), self.qd.copy(), self.effort.copy()
