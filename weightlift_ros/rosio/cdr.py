"""Little-endian CDR of the hot messages without building message objects: preallocated writers
patched in place, and readers that slice only the fields they need."""

from __future__ import annotations

import struct
from collections.abc import Sequence

import numpy as np

from weightlift_ros.model.units import FloatArray
from weightlift_ros.rosio.contract import JOINT_NAMES
from weightlift_ros.rosio.errors import BagError, CdrError

_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")


def _seq_f64(b: bytes, off: int) -> tuple[np.ndarray, int]:
    """A CDR sequence<double> at body offset ``off`` (offsets count from after the 4-byte
    encapsulation header, as CDR alignment does)."""
    off = (off + 3) & ~3
    (n,) = _U32.unpack_from(b, 4 + off)
    off += 4
    if n:
        off = (off + 7) & ~7
    end = off + 8 * n
    if 4 + end > len(b):
        raise BagError("truncated JointState")
    return np.frombuffer(b, "<f8", n, 4 + off), end


def decode_joint_state(data: bytes | memoryview) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    """(stamp_ns, position, velocity, effort) of a little-endian CDR sensor_msgs/JointState,
    without building a message (the arrays are read-only views). Equal to rosbags' and rclpy's
    deserialisation (test/test_bag.py)."""
    b = bytes(data)
    if len(b) < 16 or b[:2] != b"\x00\x01":
        raise BagError("JointState: not little-endian CDR")
    try:
        sec, nanosec = _STAMP.unpack_from(b, 4)
        off = 8
        (n,) = _U32.unpack_from(b, 4 + off)          # frame_id
        off += 4 + n
        off = (off + 3) & ~3
        (count,) = _U32.unpack_from(b, 4 + off)      # name[]
        off += 4
        for _ in range(count):
            off = (off + 3) & ~3
            (n,) = _U32.unpack_from(b, 4 + off)
            off += 4 + n
        q, off = _seq_f64(b, off)
        qd, off = _seq_f64(b, off)
        effort, off = _seq_f64(b, off)
    except struct.error:
        raise BagError("truncated JointState") from None
    return sec * 1_000_000_000 + nanosec, q, qd, effort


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
