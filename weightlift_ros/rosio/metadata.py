"""rosbag2's ``metadata.yaml`` (version 9) in the block style yaml-cpp writes, and the QoS entries in it."""

from __future__ import annotations

import json
from typing import Any

from weightlift_ros.rosio.contract import TopicSpec

METADATA_VERSION = 9
ROS_DISTRO = "jazzy"
# rmw's "infinite" duration as rosbag2 Jazzy records a discovered offer (RMW_DURATION_INFINITE).
_INFINITE = {"sec": 9223372036, "nsec": 854775807}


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
