"""ROS I/O without rclpy: the contract (names, types, QoS), CDR encoding of the hot messages, and
the trial bags (rosbag2 metadata + MCAP) written and read back."""
