"""The arm driver on MuJoCo (executable ``mujoco_driver``, node ``arm_simulator``): the simulator
node (nodes/simulator.py) and its driver core (driver/core.py) - the same services, parameters,
diagnostics, protective stop, watchdog, realtime and lockstep modes - stepping
:class:`weightlift_ros.mjsim.plant.MujocoPlant` instead of the core's plant. The controller and
the learner cannot tell which driver runs except by its physics (the ``physics`` value of its
status diagnostics)."""

from __future__ import annotations

import sys

from weightlift_ros.mjsim.plant import MujocoPlant
from weightlift_ros.nodes import runner
from weightlift_ros.nodes.simulator import ArmSimulator


class MujocoDriver(ArmSimulator):
    plant_factory = MujocoPlant


def main(args: list[str] | None = None) -> int:
    return runner.run_hot_node(MujocoDriver, args)


if __name__ == "__main__":
    sys.exit(main())
