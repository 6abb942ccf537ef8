"""The arm driver's behaviour without ROS: the stepping, the rules and the status values that the
simulator node, the MuJoCo driver and the bare arm run, and the status rules the adapter shares."""
