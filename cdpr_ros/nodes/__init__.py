"""The ROS 2 nodes: thin classes that wire topics and parameters to the core."""
