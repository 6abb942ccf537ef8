"""The weightlifter graph for a ROS 2 Jazzy install:

    ros2 launch weightlift_ros weightlift.launch.py [mode:=lockstep|realtime] [driver:=core|mujoco]
        [schedule:=learning_short.yaml] [output_dir:=bags] [namespace:=] [bare:=false] [rsp:=false]

The same three nodes and parameter files as ``weightlift graph``: ``config/graph_<mode>.yaml`` for
every node, the schedule file for the learner (it overrides config/learning.yaml, the paper's
schedule, where it differs). The launch ends by itself when the learner finishes: exit code 0 when
the learner exits with 0, 1 when it or another node fails (Ctrl-C stops every node). Only the
documented launch / launch_ros API of Jazzy is used; ``ros2 launch ... --show-args`` lists the
arguments.
"""

import os
from collections.abc import Callable
from typing import Any

from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
from launch.actions import DeclareLaunchArgument, LogInfo, OpaqueFunction, RegisterEventHandler, Shutdown
from launch.conditions import IfCondition
from launch.event_handlers import OnProcessExit
from launch.events.process import ProcessExited
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from launch import Action, LaunchContext, LaunchDescription
from weightlift_ros.model.config import load_parameters, resolve
from weightlift_ros.model.errors import ConfigError
from weightlift_ros.rosio import contract
from weightlift_ros.rosio.errors import ContractError

PACKAGE = "weightlift_ros"
# driver:= -> the executable that drives the arm (as `weightlift graph --driver`)
DRIVERS = {"core": "simulator", "mujoco": "mujoco_driver"}
RSP_PACKAGE = "robot_state_publisher"


class NodeFailed(RuntimeError):
    """Raised in the launch loop: ``ros2 launch`` then stops every node and exits with 1."""


def _on_exit(name: str, ends_the_launch: bool
             ) -> Callable[[ProcessExited, LaunchContext], list[Action] | None]:
    def handler(event: ProcessExited, context: LaunchContext) -> list[Action] | None:
        if context.is_shutdown:           # stopping anyway (Ctrl-C, or the learner ended it)
            return None
        if event.returncode != 0:
            raise NodeFailed(f"{name} exited with code {event.returncode}")
        if ends_the_launch:
            return [Shutdown(reason=f"the {name} finished")]
        raise NodeFailed(f"{name} exited before the learner finished")
    return handler


def _params(files: list[str], node: str, namespace: str) -> list[str | dict[str, Any]]:
    """The parameter files of ``node``: as files in the root namespace; in another, as the values
    each file gives the node - a file's section ``learner`` names ``/learner`` only, and the node
    is then ``/arm1/learner``."""
    if namespace == contract.ROOT:
        return list(files)
    return [load_parameters(f, node) for f in files]


def _graph(context: LaunchContext) -> list[Action]:
    """The nodes, with the arguments' values checked and the paths made absolute."""
    share = get_package_share_directory(PACKAGE)
    mode = LaunchConfiguration("mode").perform(context)       # one of its choices
    driver = DRIVERS[LaunchConfiguration("driver").perform(context)]
    graph_file = str(resolve(os.path.join(share, "config", f"graph_{mode}.yaml")))
    try:
        schedule_file = str(resolve(LaunchConfiguration("schedule").perform(context)).resolve())
    except ConfigError as e:
        raise ConfigError(f"schedule: {e} (a file name in {share}/config or a path)") from None
    # relative to the folder ros2 launch runs in, as `weightlift graph --out` is
    output_dir = os.path.abspath(LaunchConfiguration("output_dir").perform(context))
    try:
        namespace = contract.namespace(LaunchConfiguration("namespace").perform(context))
    except ContractError as e:
        raise ConfigError(str(e)) from None
    with open(os.path.join(share, "urdf", "weightlifter.urdf")) as f:
        description = f.read()

    bare = IfCondition(LaunchConfiguration("bare")).evaluate(context)
    driver_params = [*_params([graph_file], contract.DRIVER_NODE, namespace), {contract.MODE: mode}]
    adapter: list[Action] = []
    if bare:
        # The bare arm under its own name; the adapter is the driver the others talk to.
        simulator = Node(package=PACKAGE, executable=driver, name=contract.BARE_ARM_NODE,
                         namespace=namespace, output="screen",
                         parameters=[{contract.MODE: mode, contract.BARE: True}])
        adapter.append(Node(package=PACKAGE, executable="driver_adapter",
                            name=contract.DRIVER_NODE, namespace=namespace, output="screen",
                            parameters=[*driver_params,
                                        {contract.OPERATOR_NODE: contract.BARE_ARM_NODE}]))
    else:
        simulator = Node(package=PACKAGE, executable=driver, name=contract.DRIVER_NODE,
                         namespace=namespace, output="screen", parameters=driver_params)
    controller = Node(package=PACKAGE, executable="controller", name=contract.CONTROLLER_NODE,
                      namespace=namespace, output="screen",
                      parameters=_params([graph_file], contract.CONTROLLER_NODE, namespace))
    learner = Node(package=PACKAGE, executable="learner", name=contract.LEARNER_NODE,
                   namespace=namespace, output="screen",
                   parameters=[*_params([graph_file, schedule_file], contract.LEARNER_NODE,
                                        namespace), {"output_dir": output_dir},
                               # a reset over a bare arm homes it first: seconds
                               *([{"service_timeout": 120.0}] if bare else [])])
    rsp: list[Action] = []
    if IfCondition(LaunchConfiguration("rsp")).evaluate(context):
        # Checked before any node starts: a Node whose package is missing fails only when it is
        # executed, and the nodes started before it were then left running.
        try:
            get_package_share_directory(RSP_PACKAGE)
        except PackageNotFoundError:
            raise ConfigError(f"rsp:=true: {RSP_PACKAGE} is not installed (it is not among the "
                              f"PyPI wheels; a ROS install has it)") from None
        # TF from /joint_states; our simulator stays the one publisher of /robot_description
        # (with its payload), so robot_state_publisher's own copy (0 kg) is moved aside.
        rsp.append(Node(package=RSP_PACKAGE, executable=RSP_PACKAGE, namespace=namespace,
                        output="screen", parameters=[{"robot_description": description}],
                        remappings=[("robot_description",
                                     f"{RSP_PACKAGE}/robot_description")]))
    handlers = [RegisterEventHandler(OnProcessExit(target_action=action,
                                                   on_exit=_on_exit(name, name == "learner")))
                for name, action in (("learner", learner), ("simulator", simulator),
                                     ("controller", controller),
                                     *(("driver_adapter", a) for a in adapter))]
    return [LogInfo(msg=f"weightlift: {driver}{' (bare, with driver_adapter)' if bare else ''} "
                        f"in mode {mode}, namespace {namespace}, schedule {schedule_file}, "
                        f"output {output_dir}/run_NNN"),
            simulator, *adapter, controller, learner, *rsp, *handlers]


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription([
        DeclareLaunchArgument("mode", default_value="lockstep", choices=list(contract.MODES),
                              description="the simulator's mode: lockstep (one step per command, "
                                          "as fast as the graph runs, deterministic) or realtime "
                                          "(wall-clock 1 kHz)"),
        DeclareLaunchArgument("driver", default_value="core", choices=list(DRIVERS),
                              description="the arm driver: core (the simulator) or mujoco "
                                          "(mujoco_driver: the same node on MuJoCo's physics)"),
        DeclareLaunchArgument("schedule", default_value="learning_short.yaml",
                              description="the learner's schedule file: a name in the package's "
                                          "config/ or a path; it overrides config/learning.yaml "
                                          "(the paper's schedule, hours) where it differs"),
        DeclareLaunchArgument("output_dir", default_value="bags",
                              description="the learner's output folder, relative to the folder "
                                          "ros2 launch runs in; the run goes to run_000/ below "
                                          "it (trials.jsonl, the trial bags) and resumes there"),
        DeclareLaunchArgument("namespace", default_value="",
                              description="ROS namespace of the whole graph: its nodes, "
                                          "topics and services move below /NAME (two graphs "
                                          "share a ROS domain under two namespaces; empty: the "
                                          "root)"),
        DeclareLaunchArgument("bare", default_value="false", choices=["true", "false"],
                              description="the driver as a bare ros2_control arm (node bare_arm: "
                                          "/joint_states and the command topic only) made whole "
                                          "by driver_adapter, which homes it on each reset "
                                          "(either driver)"),
        DeclareLaunchArgument("rsp", default_value="false", choices=["true", "false"],
                              description="also start robot_state_publisher with the arm's URDF "
                                          "(TF of world, link1..3, payload from /joint_states); "
                                          "needs a ROS install that has robot_state_publisher "
                                          "(it is not among the PyPI wheels)"),
        OpaqueFunction(function=_graph),
    ])
