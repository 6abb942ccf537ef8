"""Message definitions, type hashes and CDR (de)serialisation from ``rosbags``' Jazzy typestore."""

from __future__ import annotations

import functools
from typing import Any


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


def stamp_ns(stamp: Any) -> int:
    """builtin_interfaces/Time to integer nanoseconds (exact)."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
