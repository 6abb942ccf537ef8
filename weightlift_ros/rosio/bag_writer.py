"""Writing a trial bag: a rosbag2 folder (``metadata.yaml`` + one MCAP file with zstd chunks and
CRCs), written under a hidden ``.<name>.partial`` folder and renamed into place when complete."""

from __future__ import annotations

import os
import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

from weightlift_ros import __version__
from weightlift_ros.rosio.contract import RECORDED, TOPICS
from weightlift_ros.rosio.errors import BagError
from weightlift_ros.rosio.metadata import METADATA_VERSION, ROS_DISTRO, dump_metadata, offered_qos
from weightlift_ros.rosio.typestore import message_definition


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
        # Every recorded topic is a schema and a channel from the start, as rosbag2's MCAP
        # storage registers them at create_topic: the summary then lists the same topics as
        # metadata.yaml and the embedded metadata record, a topic without messages included.
        self._topics = tuple(topics)
        self._schemas: dict[str, int] = {}
        self._channels = {t: self._channel(t) for t in self._topics}
        self._counts: dict[str, int] = dict.fromkeys(self._topics, 0)
        # mcap 1.6's Writer (pinned) gives a channel a Statistics count only with its first
        # message and has no public way to give one 0; an MCAP checker refuses a channel without
        # a count, so each channel starts at 0 in the Writer's own Statistics record.
        counts = vars(self._mcap)["_Writer__statistics"].channel_message_counts
        for ch in self._channels.values():
            counts.setdefault(ch, 0)
        self._t_min: int | None = None
        self._t_max = 0
        self._closed = False

    @property
    def topics(self) -> tuple[str, ...]:
        return self._topics

    def _channel(self, topic: str) -> int:
        spec = TOPICS[topic]
        text, rihs = message_definition(spec.msgtype)
        if spec.msgtype not in self._schemas:
            self._schemas[spec.msgtype] = self._mcap.register_schema(
                spec.msgtype, "ros2msg", text.encode())
        qos_text = yaml.safe_dump(offered_qos(spec), sort_keys=False).strip()
        return self._mcap.register_channel(
            topic, "cdr", self._schemas[spec.msgtype],
            {"offered_qos_profiles": qos_text, "topic_type_hash": rihs})

    def write(self, topic: str, log_time_ns: int, data: bytes | memoryview) -> None:
        if topic not in self._counts:
            return                  # not recorded in this bag
        ch = self._channels[topic]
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
                for t in self._topics],
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [self.file_name],
            "files": [{"path": self.file_name, "starting_time": {"nanoseconds_since_epoch": start},
                       "duration": {"nanoseconds": duration}, "message_count": count}],
            "custom_data": dict(self.custom_data) or None,
            "ros_distro": ROS_DISTRO,
        }

    def close(self) -> Path:
        """Finish the bag and move it into place. If that fails (a full disk), the hidden folder
        is removed before the error goes on: no ``.partial`` is left, and earlier bags are
        untouched (a crash that leaves one is cleaned by :func:`remove_partials` at the next
        start)."""
        if self._closed:
            return self.path
        try:
            return self._finish()
        except BaseException:
            self.abort()
            raise

    def _finish(self) -> Path:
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
        except OSError:
            pass                # buffered bytes a full disk refuses: the file goes anyway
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
