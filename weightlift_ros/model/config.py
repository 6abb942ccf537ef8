"""Finding and reading the package's configuration files (ROS 2 parameter-file format)."""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any

import yaml

from weightlift_ros.model.errors import ConfigError

PACKAGE = "weightlift_ros"


def config_dir() -> Path:
    """The folder holding ``arm.yaml`` and friends.

    Order: ``$WEIGHTLIFT_CONFIG_DIR``; the source checkout; ``<prefix>/share/weightlift_ros/config``
    (pip or colcon install); the ament index.
    """
    env = os.environ.get("WEIGHTLIFT_CONFIG_DIR")
    candidates = [Path(env)] if env else []
    candidates.append(Path(__file__).resolve().parents[2] / "config")
    candidates.append(Path(sys.prefix) / "share" / PACKAGE / "config")
    for c in candidates:
        if (c / "arm.yaml").is_file():
            return c
    try:
        from ament_index_python.packages import get_package_share_directory

        c = Path(get_package_share_directory(PACKAGE)) / "config"
        if (c / "arm.yaml").is_file():
            return c
    except Exception:  # noqa: BLE001 - any failure of the index means "not found there"
        pass
    raise ConfigError(f"cannot find the {PACKAGE} config folder (set WEIGHTLIFT_CONFIG_DIR)")


def resolve(path: str | os.PathLike[str]) -> Path:
    """A config file by path, or by bare name inside :func:`config_dir`."""
    p = Path(path)
    if p.is_file():
        return p
    q = config_dir() / p
    if q.is_file():
        return q
    raise ConfigError(f"config file not found: {path}")


def nest(flat: dict[str, Any]) -> dict[str, Any]:
    """ROS allows ``a.b: v`` as well as nested maps; normalise to nested maps."""
    out: dict[str, Any] = {}
    for key, value in flat.items():
        parts = key.split(".")
        d = out
        for part in parts[:-1]:
            d = d.setdefault(part, {})
        if isinstance(value, dict):
            d.setdefault(parts[-1], {}).update(nest(value))
        else:
            d[parts[-1]] = value
    return out


def load_parameters(path: str | os.PathLike[str], node: str | None = None) -> dict[str, Any]:
    """The parameters a node named ``node`` would get from a ROS parameter file.

    The ``/**`` section applies to every node; a section named after the node (with or without
    a leading slash) is merged over it.
    """
    p = resolve(path)
    with open(p, encoding="utf-8") as f:
        doc = yaml.safe_load(f) or {}
    if not isinstance(doc, dict):
        raise ConfigError(f"{p}: not a ROS parameter file (top level must be a map)")
    merged: dict[str, Any] = {}
    keys = ["/**"] + ([node, "/" + node] if node else [])
    for key in keys:
        section = doc.get(key)
        if section is None:
            continue
        params = section.get("ros__parameters") if isinstance(section, dict) else None
        if not isinstance(params, dict):
            raise ConfigError(f"{p}: section {key!r} has no ros__parameters map")
        deep_update(merged, nest(params))
    return merged


def deep_update(a: dict[str, Any], b: dict[str, Any]) -> None:
    """``b``'s values over ``a``'s, nested maps merged key by key."""
    for k, v in b.items():
        if isinstance(v, dict) and isinstance(a.get(k), dict):
            deep_update(a[k], v)
        else:
            a[k] = v


def flatten(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested maps to ROS's dotted parameter names."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, name + "."))
        else:
            out[name] = v
    return out
