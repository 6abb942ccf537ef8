"""The weightlifter graph for a real ROS 2 Jazzy install (``ros2 launch weightlift_ros
weightlift.launch.py [mode:=lockstep|realtime] [schedule:=learning_short.yaml] [output_dir:=bags]``).

The same three nodes and parameter files as ``weightlift graph``: the graph file
``config/graph_<mode>.yaml`` for every node, the schedule file for the learner. Only the
documented launch / launch_ros API is used.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument, Shutdown
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution, TextSubstitution
from launch_ros.actions import Node

from launch import LaunchDescription
from weightlift_ros.rosio import contract

PACKAGE = "weightlift_ros"


def generate_launch_description() -> LaunchDescription:
    config = os.path.join(get_package_share_directory(PACKAGE), "config")
    mode = LaunchConfiguration("mode")
    schedule = LaunchConfiguration("schedule")
    output_dir = LaunchConfiguration("output_dir")
    graph_file = PathJoinSubstitution([
        TextSubstitution(text=config),
        [TextSubstitution(text="graph_"), mode, TextSubstitution(text=".yaml")]])
    schedule_file = PathJoinSubstitution([TextSubstitution(text=config), schedule])
    return LaunchDescription([
        DeclareLaunchArgument("mode", default_value="lockstep",
                              choices=["lockstep", "realtime"],
                              description="simulator mode: lockstep or realtime"),
        DeclareLaunchArgument("schedule", default_value="learning_short.yaml",
                              description="the learner's schedule file in config/ "
                                          "(learning.yaml: the paper's)"),
        DeclareLaunchArgument("output_dir", default_value="bags",
                              description="the learner's output folder (run_NNN/ below it)"),
        Node(package=PACKAGE, executable="simulator", name=contract.DRIVER_NODE, output="screen",
             parameters=[graph_file, {"mode": mode}]),
        Node(package=PACKAGE, executable="controller", name=contract.CONTROLLER_NODE, output="screen",
             parameters=[graph_file]),
        # When the schedule ends the learner exits, and the whole launch with it.
        Node(package=PACKAGE, executable="learner", name=contract.LEARNER_NODE, output="screen",
             parameters=[graph_file, schedule_file, {"output_dir": output_dir}],
             on_exit=Shutdown(reason="the learner finished")),
    ])
