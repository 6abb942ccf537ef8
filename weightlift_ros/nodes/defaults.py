"""The nodes' parameter values when nothing else sets them: ``config/nodes.yaml`` (and, for the
learner, the schedule file ``config/learning.yaml``). A node declares each parameter with the value
read here; a key missing from the file stops the node with one line naming file and key."""

from __future__ import annotations

from typing import Any

from weightlift_ros.model.config import flatten, load_parameters
from weightlift_ros.model.errors import ConfigError
from weightlift_ros.model.world import World

NODE_DEFAULTS = "nodes.yaml"


class Defaults:
    """A node's default parameter values (dotted names), read from ``files`` in order."""

    def __init__(self, node: str, files: tuple[str, ...] = (NODE_DEFAULTS,)) -> None:
        self.node = node
        self.files = files
        self.values: dict[str, Any] = {}
        for f in files:
            self.values.update(flatten(load_parameters(f, node)))

    def __getitem__(self, name: str) -> Any:
        if name not in self.values:
            raise ConfigError(f"{' or '.join(self.files)}: {self.node}.ros__parameters.{name}: "
                              f"missing (the value of every node parameter lives there)")
        return self.values[name]


def graph_world(arm_file: str, arena_file: str) -> World:
    """The world of a node of the graph. The graph steps at the arm's dt - a driver cannot give
    the controller a finer rate than its messages (docs/model.md, "Chatter") - so a config with
    ``arm.substeps`` other than 1 is refused."""
    world = World.load(arm_file, arena_file)
    if world.arm.substeps != 1:
        raise ConfigError(f"{arm_file}: arm.substeps: {world.arm.substeps}; the ROS graph steps "
                          f"at dt (substeps 1 only; finer steps are an in-process option)")
    return world
