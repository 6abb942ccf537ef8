"""The parameter files ``weightlift graph`` hands its nodes: the given files with their node
sections renamed for a namespace, and one file per node with this command's settings."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from weightlift_ros.app.args import fail
from weightlift_ros.rosio import contract


def namespaced_file(src: Path, ns: str, folder: Path) -> Path:
    """``src`` with its node sections named for namespace ``ns`` (``/arm1/learner``): a section
    named ``learner`` applies to ``/learner`` only, not to ``/arm1/learner``. ``/**`` stays."""
    if ns == contract.ROOT:
        return src
    doc = yaml.safe_load(src.read_text()) or {}
    if not isinstance(doc, dict):
        fail(f"{src}: not a ROS parameter file (top level must be a map)")
    out = {k if k.startswith("/**") else contract.full_node_name(k.strip("/"), ns): v
           for k, v in doc.items()}
    folder.mkdir(parents=True, exist_ok=True)
    f = folder / f"{len(list(folder.iterdir())):02d}_{src.name}"
    f.write_text(yaml.safe_dump(out, sort_keys=False))
    return f


def overrides_file(folder: Path, name: str, node: str, params: dict[str, Any],
                   ns: str = contract.ROOT) -> Path | None:
    """A parameter file ``name.yaml`` with this command's settings for the ROS node ``node``,
    passed last: a ``-p`` override counts as ``/**`` and loses against a node's own section in a
    params file, a later params file wins."""
    if not params:
        return None
    folder.mkdir(parents=True, exist_ok=True)
    f = folder / f"{name}.yaml"
    f.write_text(yaml.safe_dump({contract.full_node_name(node, ns): {"ros__parameters": params}},
                                sort_keys=False))
    return f
