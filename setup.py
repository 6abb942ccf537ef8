"""ament_python package: ``colcon build`` installs the node executables to lib/weightlift_ros."""

import re
from glob import glob
from pathlib import Path

from setuptools import find_packages, setup

PACKAGE = "weightlift_ros"
# one version: weightlift_ros.__version__ (package.xml repeats it; test_cli checks they agree)
VERSION = re.search(r'^__version__ = "([^"]+)"$',
                    Path(__file__).with_name(PACKAGE).joinpath("__init__.py").read_text(),
                    re.M).group(1)

setup(
    name=PACKAGE,
    version=VERSION,
    packages=find_packages(exclude=["test", "test.*", "bench"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        # the parameter files and the Foxglove/Lichtblick layout (`weightlift view` prints its path)
        (f"share/{PACKAGE}/config", sorted(glob("config/*.yaml") + glob("config/*.json")
                                                   + glob("config/*.xml"))),
        (f"share/{PACKAGE}/launch", sorted(glob("launch/*.launch.py"))),
        # the generator's output, committed (test/test_urdf.py: equal to `weightlift urdf`)
        (f"share/{PACKAGE}/urdf", sorted(glob("urdf/*.urdf"))),
    ],
    install_requires=["setuptools"],
    # optional: the Gymnasium environments (weightlift_ros.envs) and the Ray backend for sweeps;
    # the core imports neither.
    extras_require={
        "rl": ["gymnasium>=1.0"],
        "ray": ["ray>=2.9"],
        # bench/baseline_ppo.py: skrl's PPO on JAX (CPU jaxlib), no torch
        "rl-baseline": ["gymnasium>=1.0", "skrl[jax]==2.1.1"],
    },
    zip_safe=False,
    maintainer="weightlift_ros developers",
    maintainer_email="weightlift@example.org",
    description="The robot weightlifter of Rosenstein & Barto (2001) as a ROS 2 node graph",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "weightlift = weightlift_ros.app.cli:main",
            "simulator = weightlift_ros.nodes.simulator:main",
            "driver_adapter = weightlift_ros.nodes.driver_adapter:main",
            "mujoco_driver = weightlift_ros.nodes.mujoco_driver:main",
            "controller = weightlift_ros.nodes.controller:main",
            "learner = weightlift_ros.nodes.learner:main",
            "replay = weightlift_ros.nodes.replay:main",
        ],
    },
)
