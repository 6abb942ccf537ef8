"""weightlift_ros: the robot weightlifter of Rosenstein & Barto (IJCAI 2001) as a ROS 2 package.

The core (every module here except ``weightlift_ros.nodes``) imports no rclpy.
"""

__version__ = "0.1.0"
