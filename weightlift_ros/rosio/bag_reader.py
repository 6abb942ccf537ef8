"""Reading a trial bag: its metadata and its messages with every CRC checked."""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from weightlift_ros.rosio.errors import BagError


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
