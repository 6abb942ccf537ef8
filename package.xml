<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>weightlift_ros</name>
  <version>0.1.0</version>
  <description>The robot weightlifter of Rosenstein &amp; Barto (IJCAI 2001): a simulated three-link arm
    that learns to lift heavy payloads by simple random search over a structured motor program, as a
    ROS 2 node graph (arm simulator, motor-program controller, learner) with MCAP trial bags.</description>
  <maintainer email="weightlift@example.org">weightlift_ros developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <!-- Python dependencies as rosdep keys (rosdistro rosdep/python.yaml; docs/running.md says
       how they were checked). Pins: requirements.txt. -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <!-- rosdep has no key for mcap itself: this one pip-installs mcap-ros2-support, which
       requires mcap (and mcap requires zstandard, which has no key either) -->
  <exec_depend>mcap-ros2-support</exec_depend>
  <!-- mujoco_driver -->
  <exec_depend>python3-mujoco-pip</exec_depend>
  <!-- cma (the optimizer "cmaes", search/evolution.py) has no rosdep key: pip install cma
       (requirements.txt) -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>pinocchio</test_depend>
  <test_depend>python3-yourdfpy-pip</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
