"""Trial bags (docs/bags.md): one rosbag2 bag folder per trial - ``metadata.yaml`` (version 9, the
layout rosbag2 Jazzy writes) and one MCAP file with zstd chunks, chunk CRCs and a data-section CRC.

Messages are kept as the raw CDR bytes that came off the wire, so recording costs no
deserialisation. A bag is written into a hidden ``.<name>.partial`` folder beside its final place
and renamed into place only when it is complete: a crash mid-trial leaves no half bag where a
finished one is expected, and never touches an earlier bag.

:class:`TrialStream` is the one reading of a trial's messages - samples from ``/joint_states``,
events from ``/diagnostics``, t = 0 from ``/motor_program/trial_start`` - used live by the learner
and afterwards on a bag by ``weightlift evaluate``; both then judge with
:func:`weightlift_ros.task.judge_stream`.

No rclpy here: the message definitions, hashes and the CDR decoder come from ``rosbags``' Jazzy
typestore, the container from the ``mcap`` package.
"""

from __future__ import annotations

import functools
import json
import os
import shutil
import struct
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from . import __version__
from .model import FloatArray, Task
from .task import TrialResult, judge_stream

# --- topics (docs/interfaces.md) ------------------------------------------------------------
JOINT_STATES = "/joint_states"
COMMANDS = "/effort_controller/commands"
DIAGNOSTICS = "/diagnostics"
TRIAL_START = "/motor_program/trial_start"
TRIALS = "/learner/trials"
CLOCK = "/clock"


@dataclass(frozen=True)
class TopicSpec:
    """A topic's type and the QoS its publisher offers (docs/interfaces.md)."""

    name: str
    msgtype: str
    depth: int
    reliable: bool = True
    transient_local: bool = False


TOPICS: dict[str, TopicSpec] = {t.name: t for t in (
    TopicSpec(JOINT_STATES, "sensor_msgs/msg/JointState", 1000),
    TopicSpec(COMMANDS, "std_msgs/msg/Float64MultiArray", 1000),
    TopicSpec(DIAGNOSTICS, "diagnostic_msgs/msg/DiagnosticArray", 100),
    TopicSpec(TRIAL_START, "std_msgs/msg/Header", 1, transient_local=True),
    TopicSpec(TRIALS, "diagnostic_msgs/msg/DiagnosticStatus", 10, transient_local=True),
    TopicSpec(CLOCK, "rosgraph_msgs/msg/Clock", 1, reliable=False),
)}
# What a trial bag holds by default, and what judging a trial needs of it.
RECORDED = (JOINT_STATES, COMMANDS, DIAGNOSTICS, TRIAL_START, TRIALS)
JUDGED = (JOINT_STATES, DIAGNOSTICS, TRIAL_START)

METADATA_VERSION = 9
ROS_DISTRO = "jazzy"
# rmw's "infinite" duration as rosbag2 Jazzy records a discovered offer (RMW_DURATION_INFINITE).
_INFINITE = {"sec": 9223372036, "nsec": 854775807}


class BagError(ValueError):
    """A bag is missing, incomplete or corrupt; the message names the file."""


@functools.cache
def typestore() -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


@functools.cache
def message_definition(msgtype: str) -> tuple[str, str]:
    """(ros2msg definition text with its dependencies, RIHS01 type hash) - what rosbag2 puts in
    the MCAP schema and in ``type_description_hash``."""
    ts = typestore()
    text, _ = ts.generate_msgdef(msgtype, ros_version=2)
    return text, ts.hash_rihs01(msgtype)


def decode(msgtype: str, data: bytes | memoryview) -> Any:
    return typestore().deserialize_cdr(bytes(data), msgtype)


def encode(msgtype: str, msg: Any) -> bytes:
    return bytes(typestore().serialize_cdr(msg, msgtype))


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


def stamp_ns(stamp: Any) -> int:
    """builtin_interfaces/Time to integer nanoseconds (exact)."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def offered_qos(spec: TopicSpec) -> list[dict[str, Any]]:
    """``offered_qos_profiles`` in the v9 layout (policy names, not numbers)."""
    return [{
        "history": "keep_last",
        "depth": spec.depth,
        "reliability": "reliable" if spec.reliable else "best_effort",
        "durability": "transient_local" if spec.transient_local else "volatile",
        "deadline": dict(_INFINITE),
        "lifespan": dict(_INFINITE),
        "liveliness": "automatic",
        "liveliness_lease_duration": dict(_INFINITE),
        "avoid_ros_namespace_conventions": False,
    }]


# --- YAML in yaml-cpp's block style, as rosbag2 writes metadata.yaml ------------------------
def _scalar(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if v is None:
        return "~"
    s = str(v)
    if s == "" or s != s.strip() or any(c in s for c in ":#{}[],&*!|>'\"%@`\n") \
            or s.lower() in ("true", "false", "null", "~", "yes", "no"):
        return json.dumps(s)
    try:
        float(s)
    except ValueError:
        return s
    return json.dumps(s)           # a string that looks like a number stays a string


def _is_block(v: Any) -> bool:
    return isinstance(v, (dict, list)) and len(v) > 0


def _flow(v: Any) -> str:
    if isinstance(v, dict):
        return "{}"
    if isinstance(v, list):
        return "[]"
    return _scalar(v)


def _block(value: Any, indent: int) -> list[str]:
    """Lines of a non-empty map or sequence whose entries start at column ``indent``."""
    pad = " " * indent
    out: list[str] = []
    if isinstance(value, dict):
        for k, v in value.items():
            if _is_block(v):
                out.append(f"{pad}{k}:")
                out.extend(_block(v, indent + 2))
            else:
                out.append(f"{pad}{k}: {_flow(v)}")
        return out
    for item in value:
        sub = _block(item, indent + 2) if _is_block(item) else [f"{pad}  {_flow(item)}"]
        sub[0] = f"{pad}- {sub[0][indent + 2:]}"
        out.extend(sub)
    return out


def dump_metadata(info: dict[str, Any]) -> str:
    return "\n".join(_block({"rosbag2_bagfile_information": info}, 0)) + "\n"


# --- writing --------------------------------------------------------------------------------
def partial_path(final: Path) -> Path:
    return final.parent / f".{final.name}.partial"


def remove_partials(folder: Path) -> list[Path]:
    """Drop the half-written bags a crash left in ``folder``; returns what was removed."""
    gone = []
    if folder.is_dir():
        for p in folder.glob(".*.partial"):
            shutil.rmtree(p, ignore_errors=True)
            gone.append(p)
        for p in folder.glob(".*.stale"):
            shutil.rmtree(p, ignore_errors=True)
    return gone


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


class BagWriter:
    """Writes one bag; nothing appears at ``path`` until :meth:`close` succeeds."""

    def __init__(self, path: str | os.PathLike[str], topics: Sequence[str] = RECORDED,
                 custom_data: Mapping[str, str] | None = None, chunk_size: int = 1 << 20) -> None:
        from mcap.writer import CompressionType, Writer

        self.path = Path(path)
        unknown = [t for t in topics if t not in TOPICS]
        if unknown:
            raise BagError(f"record: unknown topic(s) {unknown}; allowed: {sorted(TOPICS)}")
        self.custom_data = {str(k): str(v) for k, v in (custom_data or {}).items()}
        self._tmp = partial_path(self.path)
        if self._tmp.exists():
            shutil.rmtree(self._tmp)
        self._tmp.mkdir(parents=True)
        self.file_name = f"{self.path.name}_0.mcap"
        self._stream = open(self._tmp / self.file_name, "wb")  # closed in close() or abort()
        self._mcap = Writer(self._stream, chunk_size=chunk_size, compression=CompressionType.ZSTD,
                            enable_crcs=True, enable_data_crcs=True)
        self._mcap.start(profile="ros2", library=f"weightlift_ros {__version__} (mcap python)")
        self._channels: dict[str, int] = {}
        self._counts: dict[str, int] = {}
        schemas: dict[str, int] = {}
        for t in topics:
            spec = TOPICS[t]
            text, rihs = message_definition(spec.msgtype)
            if spec.msgtype not in schemas:
                schemas[spec.msgtype] = self._mcap.register_schema(
                    spec.msgtype, "ros2msg", text.encode())
            qos_text = yaml.safe_dump(offered_qos(spec), sort_keys=False).strip()
            self._channels[t] = self._mcap.register_channel(
                t, "cdr", schemas[spec.msgtype],
                {"offered_qos_profiles": qos_text, "topic_type_hash": rihs})
            self._counts[t] = 0
        self._t_min: int | None = None
        self._t_max = 0
        self._closed = False

    @property
    def topics(self) -> tuple[str, ...]:
        return tuple(self._channels)

    def write(self, topic: str, log_time_ns: int, data: bytes | memoryview) -> None:
        ch = self._channels.get(topic)
        if ch is None:
            return                  # not recorded in this bag
        t = int(log_time_ns)
        self._mcap.add_message(ch, log_time=t, data=bytes(data), publish_time=t,
                               sequence=self._counts[topic])
        self._counts[topic] += 1
        self._t_min = t if self._t_min is None else min(self._t_min, t)
        self._t_max = max(self._t_max, t)

    def info(self) -> dict[str, Any]:
        """The ``rosbag2_bagfile_information`` map, key order as rosbag2 Jazzy writes it."""
        start = self._t_min or 0
        duration = max(0, self._t_max - start)
        count = sum(self._counts.values())
        return {
            "version": METADATA_VERSION,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": count,
            "topics_with_message_count": [
                {"topic_metadata": {
                    "name": t,
                    "type": TOPICS[t].msgtype,
                    "serialization_format": "cdr",
                    "offered_qos_profiles": offered_qos(TOPICS[t]),
                    "type_description_hash": message_definition(TOPICS[t].msgtype)[1],
                 },
                 "message_count": self._counts[t]}
                for t in self._channels],
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [self.file_name],
            "files": [{"path": self.file_name, "starting_time": {"nanoseconds_since_epoch": start},
                       "duration": {"nanoseconds": duration}, "message_count": count}],
            "custom_data": dict(self.custom_data) or None,
            "ros_distro": ROS_DISTRO,
        }

    def close(self) -> Path:
        if self._closed:
            return self.path
        info = self.info()
        text = dump_metadata(info)
        body = text.split("\n", 1)[1]
        # rosbag2 also keeps the metadata inside the MCAP (as the "rosbag2" metadata record).
        self._mcap.add_metadata("rosbag2", {"serialized_metadata": body, "ROS_DISTRO": ROS_DISTRO})
        self._mcap.finish()
        self._stream.flush()
        os.fsync(self._stream.fileno())
        self._stream.close()
        meta = self._tmp / "metadata.yaml"
        meta.write_text(text, encoding="utf-8")
        with open(meta, "rb") as f:
            os.fsync(f.fileno())
        _fsync_dir(self._tmp)
        if self.path.exists():
            # A bag of a trial that never reached trials.jsonl (a crash in between): replace it.
            stale = self.path.parent / f".{self.path.name}.stale"
            if stale.exists():
                shutil.rmtree(stale)
            os.rename(self.path, stale)
            os.rename(self._tmp, self.path)
            shutil.rmtree(stale, ignore_errors=True)
        else:
            os.rename(self._tmp, self.path)
        _fsync_dir(self.path.parent)
        self._closed = True
        return self.path

    def abort(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self._stream.close()
        finally:
            shutil.rmtree(self._tmp, ignore_errors=True)

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def write_bag(path: str | os.PathLike[str], messages: Sequence[tuple[str, int, bytes]],
              topics: Sequence[str] = RECORDED, custom_data: Mapping[str, str] | None = None) -> Path:
    """A whole bag at once from (topic, log_time_ns, cdr bytes), in log-time order (stable, so
    equal times keep their receive order)."""
    with BagWriter(path, topics, custom_data) as w:
        for topic, t, data in sorted(messages, key=lambda m: m[1]):
            w.write(topic, t, data)
    return Path(path)


# --- reading --------------------------------------------------------------------------------
@dataclass(frozen=True)
class RawMessage:
    topic: str
    log_time_ns: int
    data: bytes
    sequence: int = 0


@dataclass(frozen=True)
class Bag:
    path: Path
    info: dict[str, Any]

    @classmethod
    def open(cls, path: str | os.PathLike[str]) -> Bag:
        p = Path(path)
        if p.name == "metadata.yaml":
            p = p.parent
        meta = p / "metadata.yaml"
        if not meta.is_file():
            raise BagError(f"{p}: not a bag folder (no metadata.yaml)")
        try:
            doc = yaml.safe_load(meta.read_text(encoding="utf-8"))
            info = doc["rosbag2_bagfile_information"]
        except (yaml.YAMLError, KeyError, TypeError) as e:
            raise BagError(f"{meta}: not rosbag2 metadata ({e})") from None
        if info.get("storage_identifier") != "mcap" or len(info.get("relative_file_paths", [])) != 1:
            raise BagError(f"{meta}: expected one MCAP file")
        return cls(p, info)

    @property
    def mcap_path(self) -> Path:
        return self.path / self.info["relative_file_paths"][0]

    @property
    def custom_data(self) -> dict[str, str]:
        return dict(self.info.get("custom_data") or {})

    @property
    def topics(self) -> dict[str, str]:
        return {t["topic_metadata"]["name"]: t["topic_metadata"]["type"]
                for t in self.info["topics_with_message_count"]}

    def messages(self, topics: Sequence[str] | None = None) -> Iterator[RawMessage]:
        """Every message in file order, with the chunk and data-section CRCs checked."""
        from mcap.records import Channel, Message
        from mcap.stream_reader import StreamReader

        channels: dict[int, str] = {}
        try:
            with open(self.mcap_path, "rb") as f:
                for rec in StreamReader(f, validate_crcs=True).records:
                    if isinstance(rec, Channel):
                        channels[rec.id] = rec.topic
                    elif isinstance(rec, Message):
                        topic = channels[rec.channel_id]
                        if topics is None or topic in topics:
                            yield RawMessage(topic, rec.log_time, rec.data, rec.sequence)
        except Exception as e:  # noqa: BLE001 - zstd, struct, CRC, truncation: all "unreadable"
            raise BagError(f"{self.mcap_path}: unreadable ({type(e).__name__}: {e})") from None

    def size_bytes(self) -> int:
        return sum(f.stat().st_size for f in self.path.iterdir() if f.is_file())


# --- the judged view of a trial ---------------------------------------------------------------
def events_of(msg: Any) -> list[tuple[int, str]]:
    """The driver's events in a DiagnosticArray: statuses with ``event`` and ``stamp_ns``."""
    out = []
    for status in msg.status:
        kv = {v.key: v.value for v in status.values}
        if "event" in kv and "stamp_ns" in kv and kv["event"]:
            out.append((int(kv["stamp_ns"]), str(kv["event"])))
    return out


def status_values(msg: Any) -> dict[str, str]:
    return {v.key: v.value for v in msg.values}


@dataclass
class TrialStream:
    """A trial's samples, events and start, read from its messages in arrival (file) order.

    A sample is a ``/joint_states`` message stamped at or after ``not_before_ns`` (the driver's
    first sample after its reset) and later than every earlier sample: the lockstep driver re-sends
    sample 0 until it is answered, and a re-sent sample is not a new one. t0 is the stamp of the
    first ``/motor_program/trial_start`` at or after ``not_before_ns``.
    """

    not_before_ns: int = 0
    t0_ns: int | None = None
    stamps: list[int] = field(default_factory=list)
    q: list[FloatArray] = field(default_factory=list)
    qd: list[FloatArray] = field(default_factory=list)
    effort: list[FloatArray] = field(default_factory=list)
    events: list[tuple[int, str]] = field(default_factory=list)
    duplicates: int = 0
    stale: int = 0
    gaps: int = 0
    dt_ns: int | None = None
    record: dict[str, str] | None = None

    def add(self, topic: str, data: bytes | memoryview) -> int:
        """Take one message; returns 1 if it was a new sample, else 0."""
        if topic == JOINT_STATES:
            s, q, qd, effort = decode_joint_state(data)
            if s < self.not_before_ns:
                self.stale += 1         # a straggler from before the driver's reset
                return 0
            if self.stamps and s <= self.stamps[-1]:
                self.duplicates += 1
                return 0
            if len(q) != 3 or len(qd) != 3 or len(effort) != 3:
                raise BagError(f"/joint_states at {s} ns: expected 3 positions, velocities and "
                               f"efforts, got {len(q)}, {len(qd)}, {len(effort)}")
            if self.stamps and self.dt_ns is not None and s - self.stamps[-1] > self.dt_ns:
                self.gaps += 1
            self.stamps.append(s)
            self.q.append(q)
            self.qd.append(qd)
            self.effort.append(effort)
            return 1
        if topic == DIAGNOSTICS:
            self.events.extend(events_of(decode(TOPICS[DIAGNOSTICS].msgtype, data)))
        elif topic == TRIAL_START:
            s = stamp_ns(decode(TOPICS[TRIAL_START].msgtype, data).stamp)
            if self.t0_ns is None and s >= self.not_before_ns:
                self.t0_ns = s
        elif topic == TRIALS:
            self.record = status_values(decode(TOPICS[TRIALS].msgtype, data))
        return 0

    def missing_samples(self, until_ns: int | None = None) -> int:
        """Samples missing between t0 and ``until_ns`` (default: the last sample) on the driver's
        dt grid - samples the transport lost."""
        if self.t0_ns is None or self.dt_ns is None or not self.stamps:
            return 0
        st = np.array(self.stamps, dtype=np.int64)
        st = st[(st >= self.t0_ns) & (st <= (until_ns if until_ns is not None else st[-1]))]
        if len(st) < 2:
            return 0
        return int(np.sum(np.diff(st) // self.dt_ns - 1))

    def arrays(self) -> tuple[np.ndarray, FloatArray, FloatArray, FloatArray]:
        n = len(self.stamps)
        def stack(rows: list[FloatArray]) -> FloatArray:
            return np.array(rows, dtype=np.float64).reshape(n, 3)
        return (np.array(self.stamps, dtype=np.int64), stack(self.q), stack(self.qd),
                stack(self.effort))

    def judge(self, task: Task) -> TrialResult | None:
        """The trial's judgement (None while undecided: the stream ends before the goal, an
        event or the time limit)."""
        if self.t0_ns is None:
            raise BagError("no /motor_program/trial_start: the trial's t = 0 is unknown")
        stamps, q, qd, effort = self.arrays()
        return judge_stream(task, self.t0_ns, stamps, q, qd, effort, self.events)

    @classmethod
    def from_messages(cls, messages: Iterator[RawMessage] | Sequence[RawMessage],
                      not_before_ns: int = 0) -> TrialStream:
        ts = cls(not_before_ns=not_before_ns)
        for m in messages:
            ts.add(m.topic, m.data)
        return ts


def evaluate_bag(path: str | os.PathLike[str], task: Task) -> dict[str, Any]:
    """Judge a trial bag from its own streams and set the result beside the record it carries."""
    bag = Bag.open(path)
    missing = [t for t in JUDGED if t not in bag.topics]
    if missing:
        raise BagError(f"{bag.path}: cannot judge without {', '.join(missing)} (not recorded)")
    stream = TrialStream.from_messages(bag.messages((*JUDGED, TRIALS)),
                                       int(bag.custom_data.get("weightlift_ros.not_before_ns", 0)))
    result = stream.judge(task)
    if result is None:
        raise BagError(f"{bag.path}: the recorded stream ends before the trial was decided")
    out: dict[str, Any] = {"bag": str(bag.path), **result.as_dict(), "samples": len(stream.stamps),
                           "t0_ns": stream.t0_ns}
    cd = bag.custom_data
    for key in ("run", "trial", "payload"):
        if f"weightlift_ros.{key}" in cd:
            out[key] = json.loads(cd[f"weightlift_ros.{key}"])
    if stream.record is not None:
        rec = stream.record
        out["recorded"] = {"outcome": rec.get("outcome"), "cost": float(rec.get("cost", "nan"))}
    return out


def agrees(a: dict[str, Any], b: dict[str, Any], tol: float = 1e-9) -> bool:
    """Same outcome and cost within ``tol``."""
    return bool(a.get("outcome") == b.get("outcome")
                and abs(float(a["cost"]) - float(b["cost"])) <= tol)
