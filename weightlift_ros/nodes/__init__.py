"""ROS 2 nodes of the weightlifter graph: thin shells over the core (docs/interfaces.md)."""
