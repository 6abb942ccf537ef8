"""The node processes of ``weightlift graph``: how each is started (``--ros-args``, namespace,
parameter files) and the graph's children on the process supervisor, their output shown with the
node's name before each line."""

from __future__ import annotations

import sys
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import IO

from weightlift_ros.rosio import contract
from weightlift_ros.run import processes
from weightlift_ros.run.processes import Child

# node executable -> (module with main(), ROS node name)
NODES = {exe: (f"weightlift_ros.nodes.{exe}", contract.EXECUTABLES[exe])
         for exe in ("simulator", "mujoco_driver", "controller", "learner", "driver_adapter")}
NODES["view"] = ("weightlift_ros.nodes.view", "view")      # with --view: Foxglove's live view
# --driver: the executable that drives the arm (the core's physics, or MuJoCo's)
DRIVERS = {"core": "simulator", "mujoco": "mujoco_driver"}


def node_argv(name: str, params_files: Sequence[Path | None], ns: str = contract.ROOT
              ) -> list[str]:
    """The command line of node executable ``name`` with ``params_files`` (None: none) in order."""
    module = NODES[name][0]
    argv = [sys.executable, "-c", f"import sys; from {module} import main; sys.exit(main())",
            "--ros-args"]
    if ns != contract.ROOT:
        argv += ["-r", f"__ns:={ns}"]
    for f in params_files:
        if f is not None:
            argv += ["--params-file", str(f)]
    return argv


class Graph:
    """The node processes, their output on ``out`` (each line prefixed by the node's name)."""

    def __init__(self, env: dict[str, str], out: IO[str] = sys.stdout, quiet: bool = False) -> None:
        self.env = env
        self.out = out
        self.quiet = quiet
        self.children = processes.Supervisor()
        self._lock = threading.Lock()

    def start(self, name: str, argv: list[str]) -> Child:
        def show(line: str) -> None:
            if not self.quiet:
                self.say(f"[{name}] {line}")

        child = self.children.start(name, argv, env=self.env, on_line=show)
        self.say(f"graph: started {name} (pid={child.pid})")
        return child

    def say(self, text: str) -> None:
        with self._lock:
            print(text, file=self.out, flush=True)

    def alive(self, name: str) -> bool:
        return self.children[name].alive()

    def stop(self, names: Sequence[str] | None = None,
             grace: float = processes.GRACE) -> dict[str, int]:
        """SIGINT to each process group, wait up to ``grace`` s, then SIGKILL what is left."""
        return self.children.stop(names, grace, on_kill=lambda c: self.say(
            f"graph: {c.name} did not stop within {grace:g} s; killing it"))
