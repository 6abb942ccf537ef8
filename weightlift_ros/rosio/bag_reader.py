"""Reading a trial bag: its metadata and its messages with every CRC checked (checking it whole is
``bag_check``)."""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from weightlift_ros.rosio import bag_check
from weightlift_ros.rosio.bag_check import McapCheck
from weightlift_ros.rosio.errors import BagError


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
        except UnicodeDecodeError as e:
            raise BagError(f"{meta}: not text (byte {e.start} is not UTF-8)") from None
        except yaml.YAMLError as e:
            raise BagError(f"{meta}: not YAML ({bag_check.yaml_problem(e)})") from None
        info = doc.get("rosbag2_bagfile_information") if isinstance(doc, dict) else None
        if not isinstance(info, dict):
            raise BagError(f"{meta}: not rosbag2 metadata (no rosbag2_bagfile_information map)")
        files = info.get("relative_file_paths")
        if info.get("storage_identifier") != "mcap" or not isinstance(files, list) or len(files) != 1:
            raise BagError(f"{meta}: expected one MCAP file (storage_identifier mcap, one "
                           f"relative_file_paths entry)")
        topics = info.get("topics_with_message_count")
        try:
            for t in topics:        # type: ignore[union-attr]
                str(t["topic_metadata"]["name"]), str(t["topic_metadata"]["type"])
                int(t["message_count"])
        except (KeyError, TypeError, ValueError):
            raise BagError(f"{meta}: topics_with_message_count: expected a list of "
                           f"{{topic_metadata: {{name, type, ...}}, message_count}}") from None
        return cls(p, info)

    def check(self, rosbag2: bool = False) -> McapCheck:
        """The whole bag checked (:func:`bag_check.check_bag`: every byte of the MCAP file, then
        metadata.yaml against it) and, with ``rosbag2``, its topics as rosbag2 lists them
        (:func:`bag_check.check_rosbag2`); a :class:`BagError` of one line names the first
        problem. Without ``rosbag2`` a bag written before every topic got a channel passes."""
        found = bag_check.check_bag(self.path, self.info)
        if rosbag2:
            bag_check.check_rosbag2(self.path, self.info, found)
        return found

    @property
    def mcap_path(self) -> Path:
        return self.path / self.info["relative_file_paths"][0]

    @property
    def custom_data(self) -> dict[str, str]:
        return dict(self.info.get("custom_data") or {})

    @property
    def topics(self) -> dict[str, str]:
        return bag_check.topic_types(self.info)

    @property
    def counts(self) -> dict[str, int]:
        """Messages per topic, as metadata.yaml says (:meth:`check` holds it to the file)."""
        return bag_check.topic_counts(self.info)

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
